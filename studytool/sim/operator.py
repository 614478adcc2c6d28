"""The synthetic operator: a person in VR holding the controller, and their study policies.

Per tick (``dt``) the operator (Sec. IV-A setup, a standard model of manual control):

1. **perceives** the loop (robot end effector) as drawn in VR with a delay (``lateral_delay_s``
   ~120 ms on x/z, ``depth_delay_s`` 130-200 ms on y) and a slowly varying perception bias
   (Ornstein-Uhlenbeck, correlation time ``bias_tau_s``) whose RMS is ``perception_sigma_m``
   laterally and ``depth_ratio`` (~1.4) times that in depth, growing by
   ``(1 + los_gain |t_y|)`` where the wire runs along the line of sight (tangent y component);
2. **guides**: pursuit of a preview point ``preview_s`` ahead on the wire (0.5-1 s at the
   current speed) plus near-point correction ``near_gain`` (1/s) of the perceived offset of the
   loop centre from the wire; the speed follows the steering law ``v = W / steer_time_s``
   (W = clearance R - a - r_w), slowed in curves by ``1 / (1 + curve_gain_m kappa)`` (kappa the
   largest curvature within the preview) and when the loop trails the hand: the lag L (s) is
   how far the loop, as seen one visual delay ago, trailed the hand of that moment along the
   wire, over the intended speed, and the speed is divided by ``1 + L / lag_scale_s``
   (movement time grows linearly with lag, by 64 % at 225 ms: MacKenzie & Ware 1993); the
   loop normal is turned toward the wire tangent ahead with ``rot_gain`` (1/s);
3. **executes**: the commanded hand velocity gets signal-dependent noise
   (``motor_noise_ratio`` x speed) and is smoothed (``motor_tau_s``); the reported controller
   pose adds physiological tremor (``tremor_hz`` 8-12 Hz, ``tremor_rms_m`` 0.05-0.15 mm) and
   Vive tracking noise (``tracking_rms_m``, sample-and-hold at 90 Hz);
4. **reacts to a collision** (the buzz and the controller's vibration) after ``reaction_s``:
   backs off along the contact normal at ``backoff_speed`` for ``backoff_s``, re-estimates
   (perception bias shrinks by ``recalibration``) and slows to ``slow_factor`` of its speed,
   recovering with time constant ``slow_tau_s``;
5. **learns** (:func:`skill`): the power law of practice on time and on noise, a warm-up dip
   at the start of a later session, and a new testbed that keeps only ``transfer_retention``
   of the practice.

The group/mode of a participant never reaches this module.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields, replace
from typing import Protocol

import numpy as np
from numba import njit

from studytool.core.testbed import Testbed
from studytool.errors import SimulationError
from studytool.types import FloatArray

TRACKING_RATE_HZ = 90.0
"""HTC Vive controller pose rate (Hz)."""


@dataclass(frozen=True, slots=True)
class OperatorProfile:
    """Per-participant parameters (units in the names; see docs/simulator.md for sources)."""

    steer_time_s: float = 0.215
    preview_s: float = 0.75
    lateral_delay_s: float = 0.12
    depth_delay_s: float = 0.16
    perception_sigma_m: float = 0.00305
    depth_ratio: float = 1.4
    los_gain: float = 0.8
    bias_tau_s: float = 1.5
    near_gain: float = 1.2
    rot_gain: float = 2.5
    rot_sigma_rad: float = 0.06
    curve_gain_m: float = 0.04
    lag_scale_s: float = 0.35
    motor_tau_s: float = 0.09
    motor_noise_ratio: float = 0.25
    tremor_hz: float = 10.0
    tremor_rms_m: float = 0.0001
    tracking_rms_m: float = 0.0002
    reaction_s: float = 0.15
    backoff_speed: float = 0.03
    backoff_s: float = 0.3
    recalibration: float = 0.8
    slow_factor: float = 0.5
    slow_tau_s: float = 2.0
    trial_speed_sd: float = 0.12
    learn_floor: float = 0.65
    learn_rate: float = 0.5
    precision_rate: float = 0.15
    warmup_dip: float = 0.08
    transfer_retention: float = 0.6
    prior_practice: float = 0.0
    robotics_experience: bool = False
    # factor-editing and survey preferences (sc_user policy, questionnaires)
    edit_prefer_depth: float = 0.5
    edit_activity: float = 0.8
    target_time_s: float = 30.0
    survey_bias: float = 0.0
    survey_noise: float = 0.8

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool):
                continue
            if not math.isfinite(v):
                raise SimulationError(f"OperatorProfile.{f.name} must be finite, got {v!r}")
            if f.name not in ("survey_bias", "prior_practice") and v < 0:
                raise SimulationError(f"OperatorProfile.{f.name} must be >= 0, got {v!r}")
        if not 0.0 < self.learn_floor <= 1.0:
            raise SimulationError(
                f"OperatorProfile.learn_floor must be in (0, 1], got {self.learn_floor!r}"
            )

    @classmethod
    def sample(cls, rng: np.random.Generator, *, robotics_experience: bool) -> OperatorProfile:
        """Draw a participant from the population prior (seeded; docs/simulator.md)."""

        def logn(median: float, sd_log: float) -> float:
            return float(median * math.exp(sd_log * rng.standard_normal()))

        return cls(
            steer_time_s=logn(0.133, 0.15),
            preview_s=float(rng.uniform(0.5, 1.0)),
            lateral_delay_s=float(np.clip(rng.normal(0.12, 0.01), 0.10, 0.14)),
            depth_delay_s=float(rng.uniform(0.13, 0.20)),
            perception_sigma_m=logn(0.00305, 0.08),
            depth_ratio=float(np.clip(rng.normal(1.4, 0.05), 1.2, 1.6)),
            near_gain=logn(1.2, 0.15),
            rot_gain=logn(2.5, 0.15),
            motor_tau_s=float(rng.uniform(0.07, 0.11)),
            motor_noise_ratio=logn(0.25, 0.2),
            tremor_hz=float(rng.uniform(8.0, 12.0)),
            tremor_rms_m=float(rng.uniform(0.05e-3, 0.15e-3)),
            reaction_s=float(np.clip(rng.normal(0.15, 0.02), 0.11, 0.22)),
            slow_factor=float(rng.uniform(0.35, 0.65)),
            learn_floor=float(np.clip(rng.normal(0.66, 0.05), 0.5, 0.8)),
            learn_rate=float(np.clip(rng.normal(0.5, 0.1), 0.25, 0.8)),
            prior_practice=1.5 if robotics_experience else 0.0,
            robotics_experience=robotics_experience,
            edit_prefer_depth=float(rng.uniform(0.2, 0.8)),
            edit_activity=float(rng.uniform(0.6, 1.0)),
            target_time_s=float(rng.uniform(25.0, 35.0)),
            survey_bias=float(rng.normal(0.0, 0.7)),
        )

    @classmethod
    def expert(cls) -> OperatorProfile:
        """The expert demonstrator whose trial gives r_d (eq. 15): long practice, low noise."""
        return cls(
            steer_time_s=0.25,
            perception_sigma_m=0.0015,
            motor_noise_ratio=0.12,
            prior_practice=100.0,
            robotics_experience=True,
            trial_speed_sd=0.0,
        )


@dataclass(frozen=True, slots=True)
class Practice:
    """What the operator has done before this trial (counts of completed trials)."""

    trials_before: int = 0
    trials_before_in_session: int = 0
    trials_on_testbed: int = 0
    session_index: int = 0

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 0:
                raise SimulationError(f"Practice.{f.name} must be an integer >= 0, got {v!r}")
        if self.trials_on_testbed > self.trials_before:
            raise SimulationError("Practice.trials_on_testbed cannot exceed trials_before")
        if self.trials_before_in_session > self.trials_before:
            raise SimulationError("Practice.trials_before_in_session cannot exceed trials_before")


@dataclass(frozen=True, slots=True)
class Skill:
    """``speed``: multiplier of the steering-law speed; ``noise``: of perception/motor noise."""

    speed: float
    noise: float


def skill(profile: OperatorProfile, practice: Practice) -> Skill:
    """Skill as a pure function of the profile and the practice (so a resumed session repeats).

    Effective practice ``n = trials_on_testbed + transfer_retention * (other trials) +
    prior_practice``. Power law of practice (Newell & Rosenbloom 1981): time ratio
    ``T(n)/T(0) = f + (1 - f)(1 + n)^-b`` (``learn_floor`` f, ``learn_rate`` b), so
    ``speed = 1 / T-ratio``; noise ``(1 + n)^-precision_rate``. The first trial of a later
    session loses ``warmup_dip`` of speed and gains it in noise (warm-up decrement).
    """
    other = practice.trials_before - practice.trials_on_testbed
    n = practice.trials_on_testbed + profile.transfer_retention * other + profile.prior_practice
    n = max(n, 0.0)
    ratio = profile.learn_floor + (1.0 - profile.learn_floor) * (1.0 + n) ** (-profile.learn_rate)
    speed = 1.0 / ratio
    noise = (1.0 + n) ** (-profile.precision_rate)
    if practice.session_index > 0 and practice.trials_before_in_session == 0:
        speed *= 1.0 - profile.warmup_dip
        noise *= 1.0 + profile.warmup_dip
    return Skill(speed=speed, noise=noise)


@dataclass(frozen=True, slots=True)
class ContactCue:
    """What the operator feels and sees of a contact: the buzz flag and the push-off direction."""

    in_contact: bool
    normal: tuple[float, float, float] = (0.0, 0.0, 0.0)


# -- the compiled per-tick kernel --------------------------------------------------------------
# State vector ``st`` (float64) layout and parameter vector ``pa`` layout of _operator_kernel.
_S_BIAS, _S_ROT, _S_V, _S_P, _S_Q = 0, 3, 6, 12, 15
_S_IDX, _S_WAS, _S_REACT, _S_BACK, _S_SLOW, _S_PEND, _S_BDIR, _S_HEAD = (
    19, 20, 21, 22, 23, 24, 27, 30,
)  # fmt: skip
_N_STATE = 31


@njit(cache=True)
def _operator_kernel(
    st: FloatArray,
    pa: FloatArray,
    hist: FloatArray,
    samples: FloatArray,
    tangents: FloatArray,
    kappa_ahead: FloatArray,
    z: FloatArray,
    robot_p: FloatArray,
    robot_q: FloatArray,
    t_s: float,
    in_contact: bool,
    cn: FloatArray,
) -> None:  # pragma: no cover - compiled; exercised through SyntheticOperator.step
    dt = pa[0]
    d_lat = int(pa[1])
    d_dep = int(pa[2])
    noise = pa[3]
    n_h = hist.shape[0]
    head = int(st[_S_HEAD])
    for k in range(3):
        hist[head, k] = robot_p[k]
    for k in range(4):
        hist[head, 3 + k] = robot_q[k]
    for k in range(3):
        hist[head, 7 + k] = st[_S_P + k]  # the hand that produced this robot pose
    il = (head - d_lat) % n_h
    idp = (head - d_dep) % n_h
    st[_S_HEAD] = (head + 1) % n_h
    # perception: delayed pose + OU bias (depth axis y larger, worse along the line of sight)
    i = int(st[_S_IDX])
    a = pa[4]
    b = pa[5]
    sig = pa[6] * noise
    sig_y = sig * pa[7] * (1.0 + pa[8] * abs(tangents[i, 1]))
    st[_S_BIAS + 0] = a * st[_S_BIAS + 0] + b * sig * z[0]
    st[_S_BIAS + 1] = a * st[_S_BIAS + 1] + b * sig_y * z[1]
    st[_S_BIAS + 2] = a * st[_S_BIAS + 2] + b * sig * z[2]
    for k in range(3):
        st[_S_ROT + k] = a * st[_S_ROT + k] + b * pa[9] * noise * z[3 + k]
    px = hist[il, 0] + st[_S_BIAS + 0]
    py = hist[idp, 1] + st[_S_BIAS + 1]
    pz = hist[il, 2] + st[_S_BIAS + 2]
    n_s = samples.shape[0]
    lo = max(0, i - 30)
    hi = min(n_s, i + 31)
    best = 1e18
    for m in range(lo, hi):
        d2 = (samples[m, 0] - px) ** 2 + (samples[m, 1] - py) ** 2 + (samples[m, 2] - pz) ** 2
        if d2 < best:
            best = d2
            i = m
    st[_S_IDX] = i
    # contact reaction (buzz + vibration)
    if in_contact and st[_S_WAS] == 0.0 and math.isinf(st[_S_REACT]):
        st[_S_REACT] = t_s + pa[10]
        for k in range(3):
            st[_S_PEND + k] = cn[k]
    st[_S_WAS] = 1.0 if in_contact else 0.0
    if t_s >= st[_S_REACT]:
        st[_S_REACT] = math.inf
        st[_S_BACK] = t_s + pa[11]
        for k in range(3):
            st[_S_BDIR + k] = st[_S_PEND + k]
            st[_S_BIAS + k] *= 1.0 - pa[12]
        st[_S_SLOW] = t_s
    # guidance: steering-law speed, pursuit of the preview point, near-point correction
    # lag (MacKenzie & Ware 1993): how far the loop trailed the hand along the wire when it
    # was seen, as a time at the intended speed; movement time grows linearly with it
    lead = 0.0
    for k in range(3):
        lead += (hist[il, 7 + k] - hist[il, k]) * tangents[i, k]
    f_lag = 1.0 / (1.0 + max(lead, 0.0) / (pa[17] * pa[13]))
    f_curve = 1.0 / (1.0 + pa[14] * kappa_ahead[i])
    f_slow = 1.0
    if not math.isinf(st[_S_SLOW]):
        f_slow = 1.0 - (1.0 - pa[15]) * math.exp(-(t_s - st[_S_SLOW]) / pa[16])
    v = pa[17] * f_lag * f_curve * f_slow
    n_prev = max(5, int(v * pa[18] / pa[19]))
    j = min(i + n_prev, n_s - 1)
    tx = samples[j, 0] - px
    ty = samples[j, 1] - py
    tz = samples[j, 2] - pz
    dist = math.sqrt(tx * tx + ty * ty + tz * tz)
    vx = vy = vz = 0.0
    if dist > 1e-9:
        vx = tx * v / dist
        vy = ty * v / dist
        vz = tz * v / dist
    ox = samples[i, 0] - px
    oy = samples[i, 1] - py
    oz = samples[i, 2] - pz
    dot = ox * tangents[i, 0] + oy * tangents[i, 1] + oz * tangents[i, 2]
    ox -= tangents[i, 0] * dot
    oy -= tangents[i, 1] * dot
    oz -= tangents[i, 2] * dot
    vx += pa[20] * ox
    vy += pa[20] * oy
    vz += pa[20] * oz
    if t_s < st[_S_BACK]:
        vx = pa[21] * st[_S_BDIR + 0]
        vy = pa[21] * st[_S_BDIR + 1]
        vz = pa[21] * st[_S_BDIR + 2]
    # orientation: loop normal (tool z of the delayed robot pose) toward the tangent ahead
    jr = min(i + max(3, n_prev // 2), n_s - 1)
    qx, qy, qz, qw = hist[il, 3], hist[il, 4], hist[il, 5], hist[il, 6]
    zx = 2.0 * (qx * qz + qw * qy)
    zy = 2.0 * (qy * qz - qw * qx)
    zz = 1.0 - 2.0 * (qx * qx + qy * qy)
    ax, ay, az = tangents[jr, 0], tangents[jr, 1], tangents[jr, 2]
    cx = zy * az - zz * ay
    cy = zz * ax - zx * az
    cz = zx * ay - zy * ax
    s = math.sqrt(cx * cx + cy * cy + cz * cz)
    ang = math.atan2(s, zx * ax + zy * ay + zz * az)
    wx = pa[22] * st[_S_ROT + 0]
    wy = pa[22] * st[_S_ROT + 1]
    wz = pa[22] * st[_S_ROT + 2]
    if s > 1e-9:
        g = pa[22] * ang / s
        wx += cx * g
        wy += cy * g
        wz += cz * g
    # motor execution: signal-dependent noise, first-order smoothing, integration
    speed = math.sqrt(vx * vx + vy * vy + vz * vz)
    sdn = pa[23] * noise * speed
    cmd0 = vx + z[6] * sdn
    cmd1 = vy + z[7] * sdn
    cmd2 = vz + z[8] * sdn
    gain = dt / (pa[24] + dt)
    st[_S_V + 0] += (cmd0 - st[_S_V + 0]) * gain
    st[_S_V + 1] += (cmd1 - st[_S_V + 1]) * gain
    st[_S_V + 2] += (cmd2 - st[_S_V + 2]) * gain
    st[_S_V + 3] += (wx - st[_S_V + 3]) * gain
    st[_S_V + 4] += (wy - st[_S_V + 4]) * gain
    st[_S_V + 5] += (wz - st[_S_V + 5]) * gain
    for k in range(3):
        st[_S_P + k] += st[_S_V + k] * dt
    # q <- exp(omega dt) * q (base-frame angular velocity)
    rx = st[_S_V + 3] * dt
    ry = st[_S_V + 4] * dt
    rz = st[_S_V + 5] * dt
    angle = math.sqrt(rx * rx + ry * ry + rz * rz)
    if angle < 1e-12:
        ex, ey, ez, ew = 0.5 * rx, 0.5 * ry, 0.5 * rz, 1.0
    else:
        sh = math.sin(0.5 * angle) / angle
        ex, ey, ez, ew = rx * sh, ry * sh, rz * sh, math.cos(0.5 * angle)
    bx, by, bz, bw = st[_S_Q + 0], st[_S_Q + 1], st[_S_Q + 2], st[_S_Q + 3]
    nx = ew * bx + ex * bw + ey * bz - ez * by
    ny = ew * by - ex * bz + ey * bw + ez * bx
    nz = ew * bz + ex * by - ey * bx + ez * bw
    nw = ew * bw - ex * bx - ey * by - ez * bz
    nn = math.sqrt(nx * nx + ny * ny + nz * nz + nw * nw)
    st[_S_Q + 0] = nx / nn
    st[_S_Q + 1] = ny / nn
    st[_S_Q + 2] = nz / nn
    st[_S_Q + 3] = nw / nn


class OperatorModel(Protocol):
    """What the sim backend needs of an operator (the synthetic one, or a scripted one)."""

    def reset(self, position: FloatArray, quaternion: FloatArray) -> None: ...

    def reported_pose(self, t_s: float) -> tuple[FloatArray, FloatArray]: ...

    def step(
        self, t_s: float, robot_p: FloatArray, robot_q: FloatArray, cue: ContactCue
    ) -> tuple[FloatArray, FloatArray]: ...


_NOISE_BLOCK = 512
"""Standard normals are drawn in blocks of this many ticks (9 per tick) from the trial's rng."""


@njit(cache=True)
def reported_position(
    st: FloatArray,
    amp: float,
    tremor_w: float,
    t_s: float,
    phase: FloatArray,
    track_noise: FloatArray,
    out: FloatArray,
) -> None:  # pragma: no cover - compiled
    """The reported controller position: true hand + tremor (``amp sin(w t + phase)``) + the
    held tracking noise."""
    w = tremor_w * t_s
    for k in range(3):
        out[k] = st[_S_P + k] + amp * math.sin(w + phase[k]) + track_noise[k]


class SyntheticOperator:
    """The per-tick operator model (module docstring); one instance per trial.

    The per-tick math runs in one compiled kernel (``_operator_kernel``) on a state vector;
    this class holds the state, draws the random numbers from the trial's generator and
    reports the controller pose.
    """

    def __init__(
        self,
        profile: OperatorProfile,
        practice: Practice,
        testbed: Testbed,
        *,
        dt_s: float,
        rng: np.random.Generator,
    ) -> None:
        if not dt_s > 0:
            raise SimulationError(f"operator tick dt_s must be > 0, got {dt_s}")
        self.prof = profile
        self.skill = skill(profile, practice)
        self.tb = testbed
        self.dt = dt_s
        self.rng = rng
        pr = profile
        d_lat = max(1, round(pr.lateral_delay_s / dt_s))
        d_dep = max(1, round(pr.depth_delay_s / dt_s))
        self._hist = np.zeros((max(d_lat, d_dep) + 1, 10))
        n_ahead = max(1, round(0.04 / testbed.spacing_m))
        k = testbed.curvature
        pad = np.concatenate([k, np.full(n_ahead, k[-1])])
        self._kappa_ahead = np.ascontiguousarray(
            np.lib.stride_tricks.sliding_window_view(pad, n_ahead).max(axis=1)
        )
        trial_speed = math.exp(pr.trial_speed_sd * float(rng.standard_normal()))
        v_nominal = testbed.clearance_m / pr.steer_time_s * self.skill.speed * trial_speed
        self._tremor_phase = rng.uniform(0.0, 2.0 * math.pi, 3)
        self._tremor_amp = pr.tremor_rms_m * math.sqrt(2.0 / 3.0)
        self._tremor_w = 2.0 * math.pi * pr.tremor_hz
        self._next_track = 0.0
        self._track_noise = np.zeros(3)
        a = math.exp(-dt_s / pr.bias_tau_s)
        self._pa = np.array(
            [
                dt_s, d_lat, d_dep, self.skill.noise, a, math.sqrt(1.0 - a * a),
                pr.perception_sigma_m, pr.depth_ratio, pr.los_gain, pr.rot_sigma_rad,
                pr.reaction_s, pr.backoff_s, pr.recalibration, pr.lag_scale_s,
                pr.curve_gain_m, pr.slow_factor, pr.slow_tau_s, v_nominal, pr.preview_s,
                testbed.spacing_m, pr.near_gain, pr.backoff_speed, pr.rot_gain,
                pr.motor_noise_ratio, pr.motor_tau_s,
            ]
        )  # fmt: skip
        self._st = np.zeros(_N_STATE)
        self._st[_S_Q + 3] = 1.0
        self._st[_S_IDX] = testbed.start_index
        self._st[_S_REACT] = math.inf
        self._st[_S_BACK] = -math.inf
        self._st[_S_SLOW] = math.inf
        self._z = np.zeros((0, 9))
        self._zi = 0
        self._cn = np.zeros(3)

    @property
    def p_hand(self) -> FloatArray:
        """True hand position (m, base frame), without tremor and tracking noise."""
        return self._st[_S_P : _S_P + 3].copy()

    @property
    def q_hand(self) -> FloatArray:
        return self._st[_S_Q : _S_Q + 4].copy()

    def reset(self, position: FloatArray, quaternion: FloatArray) -> None:
        """Hand and loop start at the same pose (the operator grabs the loop at the start)."""
        self._st[_S_P : _S_P + 3] = position
        self._st[_S_Q : _S_Q + 4] = quaternion
        self._hist[:, :3] = position
        self._hist[:, 3:7] = quaternion
        self._hist[:, 7:] = position

    def reported_pose(self, t_s: float) -> tuple[FloatArray, FloatArray]:
        """The controller pose the tracking system reports: true hand + tremor + Vive noise."""
        if t_s >= self._next_track - 1e-12:
            self._track_noise = self.rng.standard_normal(3) * (
                self.prof.tracking_rms_m / math.sqrt(3.0)
            )
            self._next_track += 1.0 / TRACKING_RATE_HZ
        p = np.empty(3)
        reported_position(
            self._st, self._tremor_amp, self._tremor_w, t_s, self._tremor_phase,
            self._track_noise, p,
        )  # fmt: skip
        return p, self._st[_S_Q : _S_Q + 4].copy()

    def step(
        self, t_s: float, robot_p: FloatArray, robot_q: FloatArray, cue: ContactCue
    ) -> tuple[FloatArray, FloatArray]:
        """Advance the hand by one tick given the robot's true pose now and the contact cue."""
        if self._zi >= len(self._z):
            self._z = self.rng.standard_normal((_NOISE_BLOCK, 9))
            self._zi = 0
        z = self._z[self._zi]
        self._zi += 1
        cn = self._cn
        cn[0], cn[1], cn[2] = cue.normal
        _operator_kernel(
            self._st,
            self._pa,
            self._hist,
            self.tb.samples,
            self.tb.tangents,
            self._kappa_ahead,
            z,
            robot_p,
            robot_q,
            t_s,
            cue.in_contact,
            cn,
        )
        return self.reported_pose(t_s)


def profile_from_mapping(values: Mapping[str, float | bool]) -> OperatorProfile:
    """Rebuild a profile from :func:`dataclasses.asdict` output (registry round trip)."""
    known = {f.name for f in fields(OperatorProfile)}
    unknown = sorted(set(values) - known)
    if unknown:
        raise SimulationError(f"unknown OperatorProfile field(s) {', '.join(unknown)}")
    return replace(OperatorProfile(), **values)  # type: ignore[arg-type]


__all__ = [
    "ContactCue",
    "OperatorModel",
    "OperatorProfile",
    "Practice",
    "Skill",
    "SyntheticOperator",
    "profile_from_mapping",
    "skill",
]
