"""The run report of ``planck-bayes reproduce --report DIR``: one HTML page,
``DIR/report.html``, and its Markdown twin, ``DIR/report.md``.

The text of the report is the Markdown that ``reproduce`` prints, copied
from standard output as it is printed (:class:`ReproduceReport`), so the
page says what the terminal said; the figures of the run are inserted after
the section they belong to. The HTML page holds every figure as a PNG data
URI and its style inline: it needs no other file and no network. The
Markdown refers to the same PNGs, written beside it in DIR.

Only the Markdown that ``reproduce`` writes is understood: headings,
paragraphs, pipe tables and inline code; everything else is escaped text.
"""

from __future__ import annotations

import base64
import html
import io
import os
import re
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from planck_bayes._io import atomic_path
from planck_bayes.errors import InputError

__all__ = ["ReportFigure", "ReproduceReport", "check_directory", "markdown_to_html",
           "render_html", "render_markdown", "reproduce_figures", "write_report", "png_bytes"]

HTML_NAME = "report.html"
MARKDOWN_NAME = "report.md"

_STYLE = """
body { font-family: system-ui, -apple-system, "Segoe UI", sans-serif; line-height: 1.45;
       max-width: 68rem; margin: 2rem auto; padding: 0 1.2rem; color: #222; }
h1 { font-size: 1.6rem; border-bottom: 2px solid #444; padding-bottom: .3rem; }
h2 { font-size: 1.3rem; margin-top: 2.2rem; border-bottom: 1px solid #bbb; }
h3 { font-size: 1.05rem; margin-top: 1.5rem; }
table { border-collapse: collapse; margin: .6rem 0 1rem; font-size: .86rem; }
th, td { border: 1px solid #ccc; padding: .2rem .55rem; }
th { background: #f0f0f0; }
td.num, th.num { text-align: right; font-variant-numeric: tabular-nums; }
tr:nth-child(even) td { background: #fafafa; }
code { background: #f3f3f3; padding: 0 .2rem; }
figure { margin: 1rem 0 1.6rem; }
figure img { max-width: 100%; height: auto; border: 1px solid #ddd; }
figcaption { font-size: .88rem; color: #444; margin-top: .3rem; }
nav { font-size: .9rem; }
""".strip()


@dataclass(frozen=True)
class ReportFigure:
    """One figure of a report.

    Attributes
    ----------
    name : str
        File name of its PNG in the report's directory, e.g. ``"report_tau.png"``.
    title : str
    caption : str
        Plain text (escaped in the HTML).
    after : str
        The heading (its start) of the section the figure follows; a
        figure whose section is not in the text goes in a last section,
        "Figures".
    png : bytes
        The image, PNG.
    """

    name: str
    title: str
    caption: str
    after: str
    png: bytes


def png_bytes(fig, *, dpi: int = 110) -> bytes:
    """A matplotlib figure as PNG bytes."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    return buf.getvalue()


def check_directory(directory) -> Path:
    """That a report can be written in ``directory``, before any work.

    Nothing is left behind: the directory is not created (that is done
    when the report is written), and the probe written to test it is
    removed.

    Raises
    ------
    InputError
        ``--report`` names a file, a path under a file, or a place that
        cannot be written (read-only, no permission, /proc).
    """
    path = Path(directory)
    if path.exists() and not path.is_dir():
        raise InputError("--report", str(directory), "is a file, not a directory")
    existing = path
    while not existing.exists():
        existing = existing.parent
    if not existing.is_dir():
        raise InputError("--report", str(directory), f"{existing} is a file, not a directory")
    try:
        os.rmdir(tempfile.mkdtemp(prefix=".planck-bayes-report-", dir=existing))
    except OSError as exc:
        raise InputError("--report", str(directory),
                         f"cannot write in {existing} ({exc.strerror or exc})") from None
    return path


# --- Markdown (the subset reproduce prints) to HTML ---------------------------------------

_HEADING = re.compile(r"^(#{1,6})\s+(.*?)\s*#*\s*$")
_NUM = ' class="num"'
_RULE = re.compile(r"^\|?\s*:?-{3,}:?\s*(\|\s*:?-{3,}:?\s*)*\|?\s*$")


def _inline(text: str) -> str:
    """Escaped text; `code` spans as <code>."""
    parts = text.split("`")
    if len(parts) % 2 == 0:  # an unmatched backtick: plain text
        return html.escape(text)
    return "".join(html.escape(p) if k % 2 == 0 else f"<code>{html.escape(p)}</code>"
                   for k, p in enumerate(parts))


def _cells(line: str) -> list[str]:
    line = line.strip()
    if line.startswith("|"):
        line = line[1:]
    if line.endswith("|"):
        line = line[:-1]
    return [c.strip() for c in line.split("|")]


def _table_html(lines: list[str]) -> str:
    head = _cells(lines[0])
    body = lines[1:]
    align = [""] * len(head)
    if body and _RULE.match(body[0]):
        align = ["num" if c.endswith(":") and not c.startswith(":") else ""
                 for c in _cells(body[0])]
        body = body[1:]
    else:  # not a table after all: the lines as text
        return "<p>" + "<br>\n".join(_inline(x) for x in lines) + "</p>"
    align += [""] * (len(head) - len(align))

    def row(cells, tag):
        return "<tr>" + "".join(
            f"<{tag}{_NUM if a else ''}>{_inline(c)}</{tag}>"
            for c, a in zip(cells, align)) + "</tr>"

    rows = [row(_cells(x) + [""] * (len(head) - len(_cells(x))), "td") for x in body]
    return ("<table>\n<thead>" + row(head, "th") + "</thead>\n<tbody>\n"
            + "\n".join(rows) + "\n</tbody>\n</table>")


def _slug(text: str) -> str:
    """An HTML id from a heading."""
    s = re.sub(r"[^a-z0-9]+", "-", text.lower()).strip("-")
    return s or "section"


def markdown_to_html(text: str) -> str:
    """HTML of the Markdown subset ``reproduce`` prints.

    Headings (``#`` to ``######``, each with an id), pipe tables (a
    column whose rule ends in ``:`` is right-aligned), paragraphs
    (consecutive lines) and inline code; every character of the text is
    escaped.

    Parameters
    ----------
    text : str

    Returns
    -------
    str
        An HTML fragment.
    """
    out, para, table = [], [], []

    def flush():
        if para:
            out.append("<p>" + _inline(" ".join(para)) + "</p>")
            para.clear()
        if table:
            out.append(_table_html(table))
            table.clear()

    for line in text.splitlines():
        stripped = line.strip()
        m = _HEADING.match(stripped)
        if m:
            flush()
            level, title = len(m.group(1)), m.group(2)
            out.append(f'<h{level} id="{_slug(title)}">{_inline(title)}</h{level}>')
        elif stripped.startswith("|"):
            if para:
                flush()
            table.append(stripped)
        elif not stripped:
            flush()
        else:
            if table:
                flush()
            para.append(stripped)
    flush()
    return "\n".join(out)


# --- assembly -----------------------------------------------------------------------------

def _sections(markdown: str) -> list[tuple[str, str]]:
    """``(heading, text)`` per level-2 section; the text before the first
    one has the heading ""."""
    sections, heading, lines = [], "", []
    for line in markdown.splitlines():
        if line.startswith("## "):
            sections.append((heading, "\n".join(lines)))
            heading, lines = line[3:].strip(), []
        lines.append(line)
    sections.append((heading, "\n".join(lines)))
    return sections


def _blocks(markdown: str, figures):
    """The report in order: ``("text", markdown)`` and ``("figure", ReportFigure)``."""
    sections = _sections(markdown)
    placed = {k: [] for k in range(len(sections))}
    loose = []
    for f in figures:
        k = next((k for k, (h, _) in enumerate(sections) if h and h.startswith(f.after)), None)
        (loose if k is None else placed[k]).append(f)
    blocks = []
    for k, (_, text) in enumerate(sections):
        blocks.append(("text", text))
        blocks.extend(("figure", f) for f in placed[k])
    if loose:
        blocks.append(("text", "## Figures"))
        blocks.extend(("figure", f) for f in loose)
    return blocks


def _check_figures(figures):
    names = [f.name for f in figures]
    if len(set(names)) != len(names):
        raise ValueError(f"two figures of one name: {names}")
    for f in figures:
        if not f.png.startswith(b"\x89PNG\r\n\x1a\n"):
            raise ValueError(f"figure {f.name} is not a PNG")
        if Path(f.name).name != f.name or not f.name.endswith(".png"):
            raise ValueError(f"figure name {f.name!r}: a file name ending in .png")


def render_markdown(markdown: str, figures) -> str:
    """The Markdown twin: the text, each figure as an image link to its
    PNG (``ReportFigure.name``, beside the Markdown file) and its caption."""
    _check_figures(figures)
    out = []
    for kind, b in _blocks(markdown, figures):
        if kind == "text":
            out.append(b.rstrip("\n") + "\n")
        else:
            out.append(f"![{b.title}]({b.name})\n\n*{b.title}.* {b.caption}\n")
    return "\n".join(out)


def render_html(markdown: str, figures, *, title: str | None = None) -> str:
    """The HTML page: the text, a table of contents, and each figure as a
    PNG data URI with its caption; inline style, no script, no link to
    anything outside the page.

    Parameters
    ----------
    markdown : str
    figures : sequence of ReportFigure
    title : str, optional
        The page's title (default: the text's first heading).
    """
    _check_figures(figures)
    if title is None:
        m = re.search(r"^#{1,6}\s+(.*)$", markdown, flags=re.M)
        title = m.group(1).strip() if m else "planck-bayes report"
    toc = [f'<li><a href="#{_slug(h)}">{html.escape(h)}</a></li>'
           for h, _ in _sections(markdown) if h]
    body = []
    for kind, b in _blocks(markdown, figures):
        if kind == "text":
            body.append(markdown_to_html(b))
        else:
            data = base64.b64encode(b.png).decode("ascii")
            body.append(
                f'<figure id="{_slug(b.name[:-4])}">\n'
                f'<img src="data:image/png;base64,{data}" alt="{html.escape(b.title, quote=True)}">\n'
                f"<figcaption><b>{html.escape(b.title)}.</b> {html.escape(b.caption)}</figcaption>\n"
                "</figure>")
    if toc:
        body.insert(1, "<nav><b>Contents</b><ul>\n" + "\n".join(toc) + "\n</ul></nav>")
    return ("<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n"
            "<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\n"
            f"<title>{html.escape(title)}</title>\n<style>\n{_STYLE}\n</style>\n</head>\n"
            "<body>\n" + "\n".join(body) + "\n</body>\n</html>\n")


def write_report(directory, markdown: str, figures, *, title: str | None = None) -> list[Path]:
    """Write DIR/report.html, DIR/report.md and each figure's PNG, atomically.

    Returns
    -------
    list of Path
        The HTML page, the Markdown file, then the PNGs.
    """
    directory = Path(directory)
    page = render_html(markdown, figures, title=title)
    twin = render_markdown(markdown, figures)
    written = []
    for f in figures:
        with atomic_path(directory / f.name, ".png") as tmp:
            tmp.write_bytes(f.png)
        written.append(directory / f.name)
    for name, text in ((MARKDOWN_NAME, twin), (HTML_NAME, page)):
        with atomic_path(directory / name) as tmp:
            tmp.write_text(text, encoding="utf-8")
    return [directory / HTML_NAME, directory / MARKDOWN_NAME] + written


# --- the figures of a reproduce run -------------------------------------------------------

def reproduce_figures(*, sim, lsq, posterior, corner_png, trace_png, bias_rows,
                      tau_factor: float) -> list[ReportFigure]:
    """The six figures of a ``reproduce`` run, from what the run computed.

    Parameters
    ----------
    sim : Simulation
        The simulated mission (detections, rings, truth, config).
    lsq : LSQResult
        Its least-squares solution, with the focal plane (step d).
    posterior : PosteriorRun
        Its posterior run (the tau history of its chain file).
    corner_png, trace_png : path
        The corner and trace plots the run wrote (embedded as they are).
    bias_rows : list of dict
        :func:`planck_bayes.studies.figures.bias_by_channel`'s rows.
    tau_factor : float
        The run's ``sampling.tau_factor``.

    Returns
    -------
    list of ReportFigure
        Transits, focal-plane offsets, corner, traces, tau history,
        cross-scan bias.
    """
    from planck_bayes.bayes.sampling.plots import tau_history_plot
    from planck_bayes.studies.figures import plot_bias
    from planck_bayes.mission.focalplane_io import focal_plane_of
    from planck_bayes.report_plots import offsets_quiver, transit_timeline
    from planck_bayes.units import ARCSEC

    det = sim.detections
    timeline = transit_timeline(det["ring"], det["mjd_tdb"], det["planet"], det["channel_ghz"],
                                group_label="channel (GHz)",
                                rings=(sim.rings["ring"], sim.rings["mjd_tdb"]))
    figures = [ReportFigure(
        "report_transits.png", "The transits on a timeline",
        f"Each tick is one detection (of {len(det)}): one band per "
        "planet, one line per channel within it; date below, ring number above.",
        "Transits of the focal plane", png_bytes(timeline))]

    fp = focal_plane_of(sim.config)
    names = np.asarray(fp.names).astype(str)
    truth = sim.truth.offsets_arcsec() if sim.truth is not None else {}
    true = np.array([truth.get(n, (np.nan, np.nan)) for n in names], dtype=float)
    rec = np.full((len(names), 2), np.nan)
    if lsq.focal_plane is not None:
        sol = lsq.focal_plane
        index = {str(n): k for k, n in enumerate(sol.detectors)}
        for i, n in enumerate(names):
            if n in index:
                k = index[n]
                rec[i] = sol.dx[k] / ARCSEC, sol.dy[k] / ARCSEC
    ok = np.isfinite(rec).all(axis=1) & np.isfinite(true).all(axis=1)
    err = np.hypot(*(rec[ok] - true[ok]).T)
    quiver = offsets_quiver(np.degrees(fp.x), np.degrees(fp.y), np.nan_to_num(true), rec,
                            names=names)
    figures.append(ReportFigure(
        "report_offsets.png", "Recovered against true focal-plane offsets",
        f"Least squares (the paper's method, step d) for {ok.sum()} of {len(names)} detectors; "
        f"largest true offset {np.nanmax(np.hypot(*true.T)) if np.isfinite(true).any() else 0:.2f} "
        f"arcsec; recovered minus true: median {np.median(err) if len(err) else np.nan:.2f}, "
        f"largest {err.max() if len(err) else np.nan:.2f} arcsec (the three largest named).",
        "Least-squares solution", png_bytes(quiver)))

    result = posterior.result
    for name, title, caption, path in (
            ("report_corner.png", "Corner plot of the posterior",
             "Black: posterior; blue: truth; red: the least-squares estimate with its 1 and 2 "
             "sigma ellipses.", corner_png),
            ("report_trace.png", "Traces of the walkers",
             f"{result.chain.shape[1]} walkers, after burn-in ({result.burn} steps) and thinning "
             f"({result.thin}).", trace_png)):
        figures.append(ReportFigure(name, title, caption, "Posterior of this mission",
                                    Path(path).read_bytes()))
    history = list(result.history)
    if history:
        png = png_bytes(tau_history_plot(history, names=list(result.names),
                                         tau_factor=tau_factor))
        caption = (f"{len(history)} convergence checks over {result.steps} steps "
                   f"(converged: {result.converged}); the chain file's tau history.")
    else:
        png = png_bytes(_no_history_figure(result.steps))
        caption = "The chain stopped before its first convergence check."
    figures.append(ReportFigure("report_tau.png", "Autocorrelation time at each check",
                                caption, "Posterior of this mission", png))
    figures.append(ReportFigure(
        "report_bias.png", "Cross-scan bias against beam FWHM",
        "Mean recovered minus true cross-scan offset per channel, the paper's method and with "
        "the planet's changing diameter in the fits, beside the paper's values.",
        "Cross-scan bias", png_bytes(plot_bias(bias_rows))))
    return figures


def _no_history_figure(steps):
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6, 1.5))
    fig.text(0.5, 0.5, f"no convergence check in {steps} steps", ha="center", va="center")
    return fig


# --- the report of a reproduce run --------------------------------------------------------

class _Copy(io.TextIOBase):
    """A text stream that writes to ``stream`` and keeps a copy."""

    def __init__(self, stream):
        self.stream, self.copy = stream, io.StringIO()

    def write(self, s):
        self.copy.write(s)
        return self.stream.write(s)

    def flush(self):
        self.stream.flush()

    def isatty(self):
        return self.stream.isatty()


class ReproduceReport:
    """The report of one ``reproduce`` run: checks DIR at once, copies
    standard output while open (``with``), then writes the page.

    Parameters
    ----------
    directory : path
        DIR of ``--report``.

    Raises
    ------
    InputError
        When DIR cannot be written (:func:`check_directory`).
    """

    def __init__(self, directory):
        self.directory = check_directory(directory)
        self._copy = None
        self._text = ""
        self._figures = None

    def __enter__(self):
        self._copy = _Copy(sys.stdout)
        sys.stdout = self._copy
        return self

    def __exit__(self, *exc):
        sys.stdout.flush()
        if sys.stdout is self._copy:
            sys.stdout = self._copy.stream
        self._text = self._copy.copy.getvalue()
        return False

    def add_run(self, **run) -> None:
        """The run's results: the keyword arguments of :func:`reproduce_figures`."""
        self._figures = reproduce_figures(**run)

    def write(self) -> list[Path]:
        """Write the page, its Markdown and the PNGs (:func:`write_report`)."""
        if self._figures is None:
            raise RuntimeError("add_run() was not called")
        return write_report(self.directory, self._text, self._figures)
