"""The self-contained HTML page that ``--html`` writes: a title, the dashboard's look (its style
sheet inlined, its header bar), the charts with plotly.js embedded once."""

from __future__ import annotations

import html as _html
from pathlib import Path

import plotly.graph_objects as go

STYLE = Path(__file__).resolve().parents[1] / "dashboard" / "static" / "style.css"

#: what a page adds to the dashboard's style: a single column of charts
_PAGE_STYLE = """
main.page { display: block; max-width: 1100px; margin: 0 auto; }
main.page .chart { min-height: 460px; margin: 1em 0; }
main.page table { border-collapse: collapse; }
main.page td, main.page th { padding: .2em .8em .2em 0; text-align: left; }
"""


def figure_page(title: str, figures: list[go.Figure], intro_html: str = "") -> str:
    """A complete HTML document with ``figures`` under a header naming ``title``.

    Parameters
    ----------
    title : str
        The page's ``<title>`` and heading (escaped here).
    figures : list of plotly Figure
        Drawn in order, each at the page's width.
    intro_html : str
        Trusted HTML (built by the caller from escaped text) shown above the charts.
    """
    style = STYLE.read_text(encoding="utf-8") + _PAGE_STYLE
    charts = "".join(
        f"<div class='chart'>{fig.to_html(include_plotlyjs=(i == 0), full_html=False, default_width='100%')}</div>"
        for i, fig in enumerate(figures)
    )
    esc = _html.escape(title)
    return (
        "<!DOCTYPE html>\n<html lang='en'><head><meta charset='utf-8'>"
        "<meta name='viewport' content='width=device-width, initial-scale=1'>"
        f"<title>{esc} - millstab</title><style>{style}</style></head><body>"
        f"<header><h1>millstab</h1><span>{esc}</span></header>"
        f"<main class='page'>{intro_html}{charts}</main></body></html>\n"
    )
