"""Every string of a report reaches the HTML as text: a fuzz puts markup in every string field of a
crafted report.json (both examples) and of a campaign's report.json and timings.json (and in the
campaign's counts, which are numbers in a genuine report), then parses the page: only the
elements the renderer writes, no event handler, no script, images only as embedded PNG."""

from __future__ import annotations

import copy
import dataclasses
import json
from html.parser import HTMLParser
from typing import Any, Callable

import pytest
from hypothesis import given, settings, strategies as st

from rapq_verify import report as rpt
from rapq_verify.campaign import load_campaign, run_campaign
from rapq_verify.campaign.html import render_campaign_html
from rapq_verify.highway import Vehicle, paper_highway
from rapq_verify.overtaking import OvertakingConfig, build_overtaking, run_overtaking

from .test_report import highway_results

FUZZ = settings(derandomize=True, deadline=None, max_examples=4)

#: The elements render_html and render_campaign_html write; anything else came from the data.
TAGS = {"html", "head", "meta", "title", "style", "body", "h1", "h2", "h3", "p", "b", "br", "div", "table", "thead",
        "tbody", "tr", "th", "td", "code", "figure", "img", "figcaption", "span", "details", "summary", "pre", "dl",
        "dt", "dd"}
ATTRS = {"lang", "charset", "name", "content", "class", "id", "alt", "src", "title"}

#: The markup every fuzzed string starts with; Hypothesis adds more characters HTML reads specially.
PAYLOADS = ("<script>alert(1)</script>", "\"><img src=x onerror=alert(1)>", "' onmouseover='alert(1)",
            "</pre></details><iframe src=javascript:alert(1)>", "<style>*{display:none}</style>", "&lt;b&gt;<b>")
markup = st.builds(lambda p, tail: p + tail, st.sampled_from(PAYLOADS),
                   st.text(alphabet="<>&\"'=/ abc", max_size=12))


class _Elements(HTMLParser):
    def __init__(self) -> None:
        super().__init__(convert_charrefs=True)
        self.tags: set[str] = set()
        self.attrs: set[str] = set()
        self.srcs: list[str] = []

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        self.tags.add(tag)
        for name, value in attrs:
            self.attrs.add(name)
            if name == "src":
                self.srcs.append(value or "")


def _assert_inert(page: str, n_strings: int) -> None:
    parsed = _Elements()
    parsed.feed(page)
    assert parsed.tags <= TAGS, parsed.tags - TAGS
    assert parsed.attrs <= ATTRS, parsed.attrs - ATTRS
    assert all(s.startswith("data:image/png;base64,") for s in parsed.srcs)
    assert "<script" not in page.lower() and "<iframe" not in page.lower()
    assert n_strings > 0


# strings whose value the renderer branches on: a crafted report that changes them is another
# report (its schema is checked on load), not a string shown to the reader
_FIXED = {("kind",), ("verdict", "status"), ("scenario_kind",)}


def _fill(obj: Any, value: Callable[[], str], path: tuple = ()) -> tuple[Any, int]:
    """``obj`` with every string (not the fixed ones, not a number written as "inf"/"nan") made ``value()``."""
    if isinstance(obj, dict):
        out, n = {}, 0
        for k, v in obj.items():
            out[k], m = _fill(v, value, path + (k,))
            n += m
        return out, n
    if isinstance(obj, list):
        items = [_fill(v, value, path + (i,)) for i, v in enumerate(obj)]
        return [v for v, _ in items], sum(m for _, m in items)
    if isinstance(obj, str) and path not in _FIXED and obj not in ("inf", "-inf", "nan") \
            and path[:3] != ("figures", "road", "safety"):
        return value(), 1
    return obj, 0


@pytest.fixture(scope="module")
def reports() -> dict[str, dict]:
    base = paper_highway()
    colliding = dataclasses.replace(base, vehicles=(Vehicle(0.0, 1.0, 16.75),) + base.vehicles[1:])
    return {"highway": json.loads(rpt.report_json(rpt.build_report(colliding, highway_results(3, colliding)))),
            "overtaking": json.loads(rpt.report_json(rpt.build_report(None, run_overtaking(
                build_overtaking(OvertakingConfig())))))}


@pytest.mark.parametrize("kind", ["highway", "overtaking"])
@FUZZ
@given(text=markup)
def test_markup_in_every_string_of_a_run_report_stays_text(reports, kind, text) -> None:
    crafted, n = _fill(copy.deepcopy(reports[kind]), lambda: text)
    assert crafted["verdict"]["status"] == ("violated" if kind == "highway" else "verified")
    page = rpt.render_html(crafted)
    _assert_inert(page, n)
    assert page.count("<img ") == len(rpt.draw_figures(crafted))


@pytest.fixture(scope="module")
def campaign(tmp_path_factory) -> tuple[dict, dict]:
    tmp = tmp_path_factory.mktemp("campaign")
    (tmp / "c.toml").write_text('name = "small"\ndescription = "four runs"\nscenario = "highway"\nfirst_seed = 1\n'
                                'seeds = 2\n\n[sweep]\nalpha = [0.0, 0.2]\n"settings.horizon_s" = [3.0]\n',
                                encoding="utf-8")
    run_campaign(load_campaign(tmp / "c.toml"), tmp / "out", backend="serial")
    return (json.loads((tmp / "out" / "report.json").read_text(encoding="utf-8")),
            json.loads((tmp / "out" / "timings.json").read_text(encoding="utf-8")))


@FUZZ
@given(text=markup)
def test_markup_in_every_string_and_count_of_a_campaign_report_stays_text(campaign, text) -> None:
    report, timings = campaign
    crafted, n = _fill(copy.deepcopy(report), lambda: text)
    crafted_timings, m = _fill(copy.deepcopy(timings), lambda: text)
    # numbers in a genuine report, interpolated into the page's first paragraph
    crafted["n_runs"] = crafted["campaign"]["seeds"] = crafted["campaign"]["first_seed"] = text
    page = render_campaign_html(crafted, crafted_timings)
    _assert_inert(page, n + m)
    assert page.count("<img ") == 4


def test_a_genuine_campaign_page_holds_its_counts(campaign) -> None:
    report, timings = campaign
    page = render_campaign_html(report, timings)
    assert f"<p>{report['n_runs']} runs: 2 variants &times; 2 seeds (from 1)" in page
    _assert_inert(page, 1)
