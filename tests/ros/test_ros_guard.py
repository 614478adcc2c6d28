"""Issue 16, defect 5: the robot-side guard (``ros/studytool_guard.py``) against real ROS 1.

Debian's rosmaster on 127.0.0.1, the guard and rospy nodes in the system Python
(``tests/support/ros1_nodes.py``): a twist publisher standing in for rosbridge's studytool
client, a recorder standing in for kortex_driver, and rosbridge's ``/client_count``. The
publisher is killed (SIGKILL: the studytool PC or rosbridge vanishing) and the recorder sees
the guard's zero twist. Bounds asserted here are wide (this machine is shared); the delay
itself is measured by ``benchmarks/bench_guard.py``.
"""

from __future__ import annotations

import ast
import json
import signal
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from tests.support.ros1 import REPO, SYSTEM_PYTHON, Ros1Graph, require_ros1, ros_env

NODES = REPO / "tests" / "support" / "ros1_nodes.py"
GUARD = REPO / "ros" / "studytool_guard.py"
ROBOT = "/my_gen3/in/cartesian_velocity"
MS = 1_000_000


@pytest.fixture
def graph(tmp_path: Path) -> Iterator[Ros1Graph]:
    require_ros1()
    with Ros1Graph(tmp_path / "ros") as g:
        yield g


def _ready(proc: subprocess.Popen[str], what: str, timeout_s: float = 30.0) -> None:
    assert proc.stdout is not None
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if line.strip() == "ready":
            return
        if not line and proc.poll() is not None:
            break
    pytest.fail(f"{what} did not start")


def _wait_subscribed(g: Ros1Graph, topic: str, n_subscribers: int, timeout_s: float = 30) -> None:
    """Until ``topic`` has ``n_subscribers`` on the master (rostopic info)."""
    import xmlrpc.client

    master = xmlrpc.client.ServerProxy(f"http://127.0.0.1:{g.port}")
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        _code, _msg, (_pubs, subs, _srvs) = master.getSystemState("/test")
        if sum(len(nodes) for name, nodes in subs if name == topic) >= n_subscribers:
            return
        time.sleep(0.1)
    pytest.fail(f"{topic} never had {n_subscribers} subscribers")


def _recorder(g: Ros1Graph, topic: str) -> subprocess.Popen[str]:
    """The robot's place: a node logging every twist it receives on ``topic``."""
    proc = g.python(NODES, "record", topic, str(g.home / "robot.jsonl"), name="robot")
    _ready(proc, "the recorder")
    return proc


def _records(g: Ros1Graph, proc: subprocess.Popen[str]) -> list[dict[str, Any]]:
    proc.send_signal(signal.SIGINT)
    proc.communicate(timeout=20)
    lines = (g.home / "robot.jsonl").read_text().splitlines()
    return [json.loads(line) for line in lines]


def _guard(g: Ros1Graph, *params: str) -> subprocess.Popen[str]:
    proc = g.python(GUARD, *params, name="guard")
    time.sleep(0.5)
    assert proc.poll() is None, g.stderr_of("guard")
    return proc


def test_the_guard_is_python_3_8_code_for_ros_noetic() -> None:
    errors = []
    for path in (GUARD, NODES, REPO / "tests" / "support" / "ros1_write_bag.py"):
        try:
            ast.parse(path.read_text(), filename=str(path), feature_version=(3, 8))
        except SyntaxError as exc:
            errors.append(f"{path.name}:{exc.lineno}: {exc.msg}")
    assert errors == []


def test_the_guards_twist_type_is_kortex_drivers() -> None:
    # Where kortex_driver is not built the guard generates TwistCommand from its .msg text;
    # ROS computes the md5 the driver was built with (published in ros_kortex's generated
    # code), so kortex_driver accepts the guard's zero twists.
    require_ros1()
    out = subprocess.run(
        [str(SYSTEM_PYTHON), "-c",
         "import sys; sys.path.insert(0, sys.argv[1]); import studytool_guard as g; "
         "c = g.message_class(g.KORTEX_TWIST_COMMAND); z = g.zero_message(c, 3); "
         "print(c._md5sum, z.reference_frame, z.twist.linear_x, z.twist.angular_z, z.duration)",
         str(GUARD.parent)],
        capture_output=True, text=True, check=True, env=ros_env(None), timeout=60,
    )  # fmt: skip
    assert out.stdout.split() == ["16dcfd20a022a10eea1f05e5a9cbb18a", "3", "0.0", "0.0", "0"]


def test_killed_commands_get_a_zero_twist_after_the_timeout(graph: Ros1Graph) -> None:
    rec = _recorder(graph, ROBOT)
    guard = _guard(graph, "_timeout_ms:=200")
    _wait_subscribed(graph, ROBOT, 2)  # the robot and the guard listen
    pub = graph.python(NODES, "publish", ROBOT, "100", name="studytool")
    time.sleep(1.5)
    pub.kill()  # SIGKILL: no goodbye, the last command was a motion
    pub.wait(10)
    time.sleep(1.0)
    got = _records(graph, rec)
    assert guard.poll() is None
    moving = [r for r in got if not r["zero"]]
    zeros = [r for r in got if r["zero"]]
    assert len(moving) > 50 and all(r["from"] != "/studytool_guard" for r in moving)
    # No zero while the commands flowed; exactly one after they stopped, from the guard.
    assert [r["from"] for r in zeros] == ["/studytool_guard"]
    delay_ms = (zeros[0]["t"] - moving[-1]["t"]) / MS
    # The deadline: 200 ms after the last command (the guard and the robot receive it at the
    # same moment, give or take loopback transport); never before. How close to 200 ms on a
    # quiet machine: benchmarks/bench_guard.py.
    assert 195.0 <= delay_ms < 700.0, delay_ms


def test_relay_mode_forwards_the_commands_and_stops_the_robot(graph: Ros1Graph) -> None:
    rec = _recorder(graph, ROBOT)
    _guard(graph, "_input_topic:=/studytool/cartesian_velocity", f"_output_topic:={ROBOT}",
           "_timeout_ms:=150")  # fmt: skip
    _wait_subscribed(graph, "/studytool/cartesian_velocity", 1)
    pub = graph.python(NODES, "publish", "/studytool/cartesian_velocity", "100", name="studytool")
    time.sleep(1.5)
    pub.kill()
    pub.wait(10)
    time.sleep(1.0)
    got = _records(graph, rec)
    # Everything the robot got came from the guard: the relayed commands, then its zero.
    assert got and {r["from"] for r in got} == {"/studytool_guard"}
    moving = [r for r in got if not r["zero"]]
    assert len(moving) > 50 and all(abs(r["lx"] - 0.05) < 1e-7 for r in moving)
    assert got[-1]["zero"] and sum(r["zero"] for r in got) == 1
    assert (got[-1]["t"] - moving[-1]["t"]) / MS >= 145.0


def test_a_rosbridge_client_leaving_stops_the_robot_at_once(graph: Ros1Graph) -> None:
    rec = _recorder(graph, ROBOT)
    count = graph.python(NODES, "client_count", "/client_count", name="rosbridge")
    _ready(count, "the client counter")
    assert count.stdin is not None and count.stdout is not None
    count.stdin.write("2\n")  # the VR PC and studytool are connected
    count.stdin.flush()
    assert count.stdout.readline().startswith("count 2 ")
    _guard(graph, "_timeout_ms:=5000")  # a long timeout: only the disconnect can act
    _wait_subscribed(graph, "/client_count", 1)
    time.sleep(0.5)
    count.stdin.write("1\n")  # one of them left
    count.stdin.flush()
    t_drop = int(count.stdout.readline().split()[2])
    time.sleep(1.0)
    zeros = [r for r in _records(graph, rec) if r["zero"]]
    assert [r["from"] for r in zeros] == ["/studytool_guard"]
    # at once: far sooner than the 5 s timeout (measured: bench_guard.py)
    assert 0 < (zeros[0]["t"] - t_drop) / MS < 1000.0


def test_the_guard_sends_a_zero_twist_when_it_shuts_down(graph: Ros1Graph) -> None:
    rec = _recorder(graph, ROBOT)
    guard = _guard(graph, "_timeout_ms:=5000")
    _wait_subscribed(graph, ROBOT, 2)
    time.sleep(0.5)
    guard.send_signal(signal.SIGINT)  # Ctrl-C, roslaunch stopping it, rosnode kill
    guard.wait(20)
    time.sleep(0.5)
    zeros = [r for r in _records(graph, rec) if r["zero"]]
    assert [r["from"] for r in zeros] == ["/studytool_guard"]
    assert "shutting down" in graph.stderr_of("guard")


def test_the_launch_file_starts_the_guard_with_its_arguments(graph: Ros1Graph) -> None:
    rec = _recorder(graph, "/lab_arm/in/cartesian_velocity")
    graph.env["ROS_PACKAGE_PATH"] = str(REPO / "ros")  # the guard's folder, not built
    launch = graph.start(
        ["roslaunch", "--wait", "studytool_guard", "studytool_guard.launch",
         "robot_name:=lab_arm", "timeout_ms:=300"],
        name="roslaunch",
    )  # fmt: skip
    _wait_subscribed(graph, "/lab_arm/in/cartesian_velocity", 2, timeout_s=60)
    pub = graph.python(NODES, "publish", "/lab_arm/in/cartesian_velocity", "100", name="pub")
    time.sleep(1.0)
    pub.kill()
    pub.wait(10)
    time.sleep(1.2)
    got = _records(graph, rec)
    zeros = [r for r in got if r["zero"]]
    assert [r["from"] for r in zeros] == ["/studytool_guard"], graph.stderr_of("roslaunch")
    moving = [r for r in got if not r["zero"]]
    assert (zeros[0]["t"] - moving[-1]["t"]) / MS >= 295.0  # timeout_ms:=300 from the launch
    launch.send_signal(signal.SIGINT)
    launch.wait(30)
