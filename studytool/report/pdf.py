"""PDF report with reportlab (A4 by default, letter on request): tables and figures (PNG).

The font is matplotlib's bundled DejaVu Sans (for ±, ², η), so no system font is needed.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Literal
from xml.sax.saxutils import escape

from studytool.errors import ReportError
from studytool.figures.plots import bold_font_path, font_path
from studytool.report.content import ReportContent, TableBlock

PageSize = Literal["a4", "letter"]
_FONT, _BOLD = "StudytoolSans", "StudytoolSans-Bold"


def _register_fonts() -> None:
    from reportlab.pdfbase import pdfmetrics
    from reportlab.pdfbase.ttfonts import TTFont

    if _FONT in pdfmetrics.getRegisteredFontNames():
        return
    try:
        pdfmetrics.registerFont(TTFont(_FONT, str(font_path())))
        pdfmetrics.registerFont(TTFont(_BOLD, str(bold_font_path())))
    except Exception as exc:  # reportlab raises TTFError and plain Exceptions
        raise ReportError(f"cannot load the PDF font from matplotlib ({exc})") from None


def _styles() -> dict[str, Any]:
    from reportlab.lib import colors
    from reportlab.lib.styles import ParagraphStyle

    base = ParagraphStyle("body", fontName=_FONT, fontSize=9, leading=11.5, spaceAfter=4)
    return {
        "body": base,
        "title": ParagraphStyle(
            "title", parent=base, fontName=_BOLD, fontSize=16, leading=20, spaceAfter=8
        ),
        "h2": ParagraphStyle(
            "h2", parent=base, fontName=_BOLD, fontSize=12, leading=15, spaceBefore=10, spaceAfter=5
        ),
        "caption": ParagraphStyle(
            "caption",
            parent=base,
            fontName=_BOLD,
            fontSize=8.5,
            leading=10.5,
            spaceBefore=4,
            spaceAfter=2,
        ),
        "cell": ParagraphStyle("cell", parent=base, fontSize=7, leading=8.4, spaceAfter=0),
        "head": ParagraphStyle(
            "head", parent=base, fontName=_BOLD, fontSize=7, leading=8.4, spaceAfter=0
        ),
        "figcap": ParagraphStyle(
            "figcap", parent=base, fontSize=8, leading=10, textColor=colors.HexColor("#444444")
        ),
        "banner": ParagraphStyle(
            "banner",
            parent=base,
            fontName=_BOLD,
            fontSize=11,
            leading=14,
            backColor=colors.HexColor("#fff3cd"),
            borderColor=colors.HexColor("#d39e00"),
            borderWidth=2,
            borderPadding=6,
            spaceBefore=6,
            spaceAfter=12,
        ),
    }


_PAD = 13.0
"""Left plus right cell padding (reportlab's default 6 pt each) and a point to spare."""
_UNBROKEN = 12
"""A cell of at most this many characters is kept on one line (``< .001``, ``F(2, 9)``)."""


def text_width(text: str, font: str = _FONT) -> float:
    """Width (pt) of ``text`` in a 7 pt table cell (fonts registered)."""
    from reportlab.pdfbase.pdfmetrics import stringWidth

    return float(stringWidth(text, font, 7))


def _col_widths(t: TableBlock, width: float) -> list[float]:
    """Column widths (pt) summing to ``width``: each column at least as wide as its longest
    word (header, bold) and its short cells (a word wider than 40 % of the page, a hash say,
    may wrap), the rest shared by how much text each has."""
    floors: list[float] = []
    wants: list[float] = []
    for j, head in enumerate(t.header):
        cells = [r[j] for r in t.rows[:200]]
        words = [text_width(w, _BOLD) for w in head.split()]
        for c in cells:
            pieces = [c] if len(c) <= _UNBROKEN else c.split()
            words.extend(text_width(w, _FONT) for w in pieces)
        floors.append(min(max(words, default=0.0) + _PAD, 0.4 * width))
        longest = max([text_width(head, _BOLD), *(text_width(c, _FONT) for c in cells)])
        wants.append(min(longest, 70 * 4.2) + _PAD)
    if sum(floors) >= width:  # too many columns to keep every word whole: by text alone
        total = sum(wants)
        return [width * w / total for w in wants]
    extra = width - sum(floors)
    more = [max(w - f, 0.0) for w, f in zip(wants, floors, strict=True)]
    if sum(more) <= extra:  # everything fits on one line: the slack in proportion
        total = sum(wants)
        return [w + (extra - sum(more)) * w / total for w in wants]
    share = extra / sum(more)
    return [f + m * share for f, m in zip(floors, more, strict=True)]


def _table(t: TableBlock, width: float, st: dict[str, Any]) -> list[Any]:
    from reportlab.lib import colors
    from reportlab.platypus import KeepTogether, Paragraph, Table, TableStyle

    if not t.rows:
        return [Paragraph(escape(t.caption) + ": (no rows)", st["body"])]
    widths = _col_widths(t, width)
    data: list[list[Any]] = [[Paragraph(escape(h), st["head"]) for h in t.header]]
    for row in t.rows:
        # A Paragraph per cell wraps long text but costs ~50x a plain string; a cell whose
        # text fits its column stays a string.
        data.append(
            [
                c if text_width(c) < w - _PAD else Paragraph(escape(c), st["cell"])
                for c, w in zip(row, widths, strict=True)
            ]
        )
    table = Table(data, colWidths=widths, repeatRows=1, hAlign="LEFT")
    table.setStyle(
        TableStyle(
            [
                ("FONT", (0, 1), (-1, -1), _FONT, 7, 8.4),
                ("GRID", (0, 0), (-1, -1), 0.25, colors.HexColor("#bbbbbb")),
                ("BACKGROUND", (0, 0), (-1, 0), colors.HexColor("#eeeeee")),
                ("VALIGN", (0, 0), (-1, -1), "TOP"),
                ("TOPPADDING", (0, 0), (-1, -1), 1.5),
                ("BOTTOMPADDING", (0, 0), (-1, -1), 1.5),
            ]
        )
    )
    caption = Paragraph(escape(t.caption), st["caption"])
    if len(t.rows) <= 25:
        return [KeepTogether([caption, table])]
    return [caption, table]


def _opaque_png(path: Path) -> Any:
    """The PNG flattened onto white (RGB), so the PDF holds one image per figure, no mask."""
    import io

    from PIL import Image as PILImage

    try:
        with PILImage.open(path) as im:
            rgba = im.convert("RGBA")
    except OSError as exc:
        raise ReportError(f"{path}: cannot read figure ({exc})") from None
    flat = PILImage.new("RGB", rgba.size, (255, 255, 255))
    flat.paste(rgba, mask=rgba.getchannel("A"))
    buf = io.BytesIO()
    flat.save(buf, format="PNG")
    buf.seek(0)
    return buf


def _doc_class() -> Any:
    from reportlab.platypus import SimpleDocTemplate

    class Doc(SimpleDocTemplate):  # type: ignore[misc]
        """Adds every section heading (style ``h2``) to the PDF outline (bookmarks)."""

        def afterFlowable(self, flowable: Any) -> None:
            style = getattr(flowable, "style", None)
            if style is None or style.name != "h2" or flowable.getPlainText() == "Contents":
                return
            self._sections = getattr(self, "_sections", 0) + 1
            key = f"outline{self._sections}"
            self.canv.bookmarkPage(key)
            self.canv.addOutlineEntry(flowable.getPlainText(), key, level=0)

    return Doc


def _Doc(*args: Any, **kwargs: Any) -> Any:
    return _doc_class()(*args, **kwargs)


def write_pdf(content: ReportContent, path: Path, *, page: PageSize = "a4") -> Path:
    """Render ``content`` to ``path``; figures are embedded as their PNG files."""
    from reportlab.lib.pagesizes import A4, letter
    from reportlab.lib.units import mm
    from reportlab.platypus import Image, KeepTogether, Paragraph

    _register_fonts()
    st = _styles()
    size = A4 if page == "a4" else letter
    margin = 15 * mm
    width = size[0] - 2 * margin
    story: list[Any] = [Paragraph(escape(content.title), st["title"])]
    story.append(Paragraph(escape(content.generated), st["body"]))
    story.append(
        Paragraph(
            escape(content.banner),
            st["banner"] if content.banner_level == "simulated" else st["body"],
        )
    )
    # Contents: one linked line per section, and the same as the PDF's outline (bookmarks),
    # so the document is built in one pass (a table of contents with page numbers needs a
    # second and third build of the whole PDF).
    story.append(Paragraph("Contents", st["h2"]))
    for k, sec in enumerate(content.sections):
        story.append(
            Paragraph(
                f'<link destination="sec{k}" color="#1a4f8a">{escape(sec.title)}</link>', st["body"]
            )
        )
    for k, sec in enumerate(content.sections):
        story.append(Paragraph(f'<a name="sec{k}"/>{escape(sec.title)}', st["h2"]))
        story.extend(Paragraph(escape(p), st["body"]) for p in sec.paragraphs)
        for t in sec.tables:
            story.extend(_table(t, width, st))
        for name in sec.figures:
            fig = content.figures[name]
            img = Image(_opaque_png(fig.png))
            scale = min(width / img.imageWidth, (size[1] * 0.42) / img.imageHeight)
            img.drawWidth, img.drawHeight = img.imageWidth * scale, img.imageHeight * scale
            number = content.figure_numbers.get(name, "")
            cap = Paragraph(f"Figure {number}: {escape(fig.caption)}", st["figcap"])
            story.append(KeepTogether([img, cap]))

    def footer(canvas: Any, doc: Any) -> None:
        canvas.saveState()
        canvas.setFont(_FONT, 7)
        label = "SIMULATED DATA · " if content.banner_level == "simulated" else ""
        canvas.drawString(margin, 8 * mm, f"{label}{content.title}")
        canvas.drawRightString(size[0] - margin, 8 * mm, f"page {doc.page}")
        canvas.restoreState()

    try:
        doc = _Doc(
            str(path),
            pagesize=size,
            leftMargin=margin,
            rightMargin=margin,
            topMargin=margin,
            bottomMargin=margin,
            title=content.title,
            author="studytool",
            subject=content.generated,
            creator=content.generated.split(" by ", 1)[-1],
            keywords=content.banner_level,
            invariant=1,
        )
        doc.build(story, onFirstPage=footer, onLaterPages=footer)
    except OSError as exc:
        raise ReportError(f"{path}: cannot write the PDF report ({exc.strerror})") from None
    return path
