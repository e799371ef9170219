"""MkDocs hooks of pbrlab's site (``hooks:`` in mkdocs.yml; this folder is excluded from the site).

* The figures of ``pbrlab reproduce`` are drawn at build time: :func:`pbrlab.study.paper.run_study`
  (about half a second once the compiled kernels are cached) and
  :func:`pbrlab.report.reproduce.draw_figures`, the very functions ``pbrlab reproduce`` calls, into a
  temporary folder; the PNG files enter the site as ``figures/*.png`` (nothing is written into docs/).
  The claims table of the study replaces ``<!-- pbrlab:claims -->`` and its timings
  ``<!-- pbrlab:timing -->``.
* Docstrings use Sphinx roles (``:func:`pbrlab.simulate```, ``:class:`~pbrlab.control.Sample```);
  :class:`SphinxRoles` renders each as code, linked to its API entry when the site documents that
  object (an optional cross-reference of mkdocs-autorefs: an unknown target is plain code, not a warning).
"""

from __future__ import annotations

import re
import tempfile
import time
import xml.etree.ElementTree as etree
from pathlib import Path

from markdown import Extension
from markdown.inlinepatterns import InlineProcessor
from mkdocs.plugins import event_priority
from mkdocs.structure.files import File

ROLE = r":(?:py:)?(?:func|class|mod|data|meth|attr|exc|obj|const):`(?P<body>[^`]+)`"
FIGURES = "figures"
_study: dict = {}


class _RoleProcessor(InlineProcessor):
    def handleMatch(self, m: re.Match, data: str):  # noqa: N802 (markdown's API)
        body = m.group("body").strip()
        title = None
        explicit = re.fullmatch(r"(?P<title>.+?)\s*<(?P<target>[^>]+)>", body)
        if explicit:
            title, body = explicit.group("title"), explicit.group("target")
        short = body.startswith("~")
        target = body.lstrip("~.")
        shown = title or (target.rsplit(".", 1)[-1] if short else target)
        el = etree.Element("autoref", {"identifier": target, "optional": ""})
        code = etree.SubElement(el, "code")
        code.text = shown
        return el, m.start(0), m.end(0)


class SphinxRoles(Extension):
    """``:role:`target``` as code, optionally cross-referenced (before the backtick pattern, priority 190)."""

    def extendMarkdown(self, md):  # noqa: N802 (markdown's API)
        md.inlinePatterns.register(_RoleProcessor(ROLE, md), "pbrlab_sphinx_roles", 200)


@event_priority(100)
def on_config(config):
    config.markdown_extensions.append(SphinxRoles())
    return config


def _draw() -> list[tuple[str, bytes]]:
    from pbrlab.report.reproduce import draw_figures
    from pbrlab.study.paper import run_study

    t0 = time.perf_counter()
    study = run_study()
    with tempfile.TemporaryDirectory(prefix="pbrlab-docs-") as tmp:
        names = draw_figures(study, Path(tmp))
        out = [(name, (Path(tmp) / name).read_bytes()) for name in names]
    _study.update(claims=study.claims, seconds=study.seconds, draw=time.perf_counter() - t0)
    return out


def on_files(files, config):
    for name, content in _draw():
        files.append(File.generated(config, name, content=content))
    return files


def _claims_table() -> str:
    rows = ["| claim | section | criterion | numbers | verdict |", "|---|---|---|---|---|"]
    for c in _study["claims"]:
        cells = [c.claim, c.where, c.criterion, c.evidence, f"**{c.verdict}**"]
        rows.append("| " + " | ".join(str(x).replace("|", "\\|") for x in cells) + " |")
    return "\n".join(rows)


def _margins_table() -> str:
    """Gain and phase margins of the linearized sampled-data loops at the paper's setpoints (pbrlab.interop.lti)."""
    from pbrlab.interop.lti import margins_table

    rows = ["| setpoint | q0 [µmol m^-2 s^-1] | y_ref [kg m^-3] | loop | tuning | gain margin [-] (dB) | "
            "phase margin [deg] | stable |", "|---|---|---|---|---|---|---|---|"]
    for r in margins_table():
        tuning = ", ".join(f"{k} = {v:g}" if isinstance(v, float) else f"{k} = {v}" for k, v in r["tuning"].items())
        rows.append(f"| {r['setpoint']} | {r['q0']:g} | {r['y_ref']:g} | {r['loop']} | {tuning} | "
                    f"{r['gain_margin']:.2f} ({r['gain_margin_dB']:.1f}) | {r['phase_margin_deg']:.1f} | "
                    f"{'yes' if r['stable'] else 'no'} |")
    return "\n".join(rows)


def on_page_markdown(markdown: str, page, config, files) -> str:
    if "<!-- pbrlab:" not in markdown:
        return markdown
    if "<!-- pbrlab:margins -->" in markdown:
        markdown = markdown.replace("<!-- pbrlab:margins -->", _margins_table())
    s = _study["seconds"]
    timing = (f"This build computed the study in {s['total']:.1f} s and drew the figures in "
              f"{_study['draw'] - s['total']:.1f} s.")
    return markdown.replace("<!-- pbrlab:claims -->", _claims_table()).replace("<!-- pbrlab:timing -->", timing)
