"""The reports in a real browser: headless Chromium loads report.html of both examples and a campaign's.

Each page must load without a console error, decode every image (``naturalWidth > 0``),
and fit the page width (no element beyond the viewport except inside a scrolling box), at
a desktop and a narrow width. A full-page screenshot of each is kept under
``out/browser/`` (the CI artefact). The scenarios and the campaign carry markup in their
names and descriptions: the page must show it as text, run no script and hold no element
the report does not write.

Locally the test is skipped when Chromium, chromedriver or Selenium is missing
(``apt-get install chromium chromium-driver``); with ``CI=true`` it fails instead.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SHOTS = ROOT / "out" / "browser"
WIDTHS_PX = (1280, 760)

#: Markup a reader's scenario might hold; a page that ran it would set ``window.__xss``.
PAYLOAD = ("<script>window.__xss = 1</script><img src=x onerror=\"window.__xss = 2\">"
           "' onmouseover='window.__xss = 3' \"><b>bold</b>")


def _browser_or_reason() -> tuple[str, str] | str:
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    driver = shutil.which("chromedriver")
    try:
        import selenium  # noqa: F401
    except ImportError:
        return "selenium is not installed (the test extra)"
    if chromium is None or driver is None:
        return "Chromium or chromedriver is missing (apt-get install chromium chromium-driver)"
    return chromium, driver


@pytest.fixture(scope="module")
def browser():
    found = _browser_or_reason()
    if isinstance(found, str):
        if os.environ.get("CI") == "true":
            pytest.fail(f"CI=true and the browser test cannot run: {found}")
        pytest.skip(found)
    chromium, driver_path = found
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    options = webdriver.ChromeOptions()
    options.binary_location = chromium
    for arg in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
                "--hide-scrollbars", f"--window-size={WIDTHS_PX[0]},1000", "--force-device-scale-factor=1"):
        options.add_argument(arg)
    options.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    driver = webdriver.Chrome(service=Service(driver_path), options=options)
    try:
        yield driver
    finally:
        driver.quit()


def _toml_string(text: str) -> str:
    return json.dumps(text)          # a TOML basic string: JSON's escapes for these characters


def _scenario_with_markup(tmp: Path, shipped: str) -> Path:
    text = (ROOT / "rapq_verify" / "scenarios" / f"{shipped}.toml").read_text(encoding="utf-8")
    lines = []
    for line in text.splitlines():
        if line.startswith("name = "):
            line = f"name = {_toml_string(shipped + ' ' + PAYLOAD)}"
        elif line.startswith("description = "):
            line = f"description = {_toml_string('described as ' + PAYLOAD)}"
        lines.append(line)
    path = tmp / f"{shipped}-markup.toml"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "rapq_verify", *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=600)


@pytest.fixture(scope="module")
def pages(tmp_path_factory) -> dict[str, Path]:
    """report.html of a colliding Example 1 run, of Example 2 and of a 4-run campaign, all with markup."""
    tmp = tmp_path_factory.mktemp("browser")
    highway, overtaking = _scenario_with_markup(tmp, "highway"), _scenario_with_markup(tmp, "overtaking")
    out = {}
    # an oncoming vehicle in the ego's lane: every run collides, so every witness is drawn
    done = _cli("run", str(highway), "--runs", "2", "--set", "settings.horizon_s=3", "--set", "vehicles[1].y_m=1",
                "--set", "vehicles[1].speed_mps=-20", "--set", "vehicles[1].x_m=45", "--out", str(tmp / "hw"))
    assert done.returncode == 1, done.stderr            # violated
    out["highway"] = tmp / "hw" / "report.html"
    done = _cli("run", str(overtaking), "--out", str(tmp / "ot"))
    assert done.returncode == 0, done.stderr
    out["overtaking"] = tmp / "ot" / "report.html"
    campaign = tmp / "c.toml"
    campaign.write_text(f"name = {_toml_string('camp ' + PAYLOAD)}\n"
                        f"description = {_toml_string('swept ' + PAYLOAD)}\n"
                        f"scenario = {_toml_string(str(highway))}\nfirst_seed = 3\nseeds = 2\n\n[sweep]\n"
                        "alpha = [0.0, 0.2]\n\"settings.horizon_s\" = [3.0]\n", encoding="utf-8")
    done = _cli("campaign", str(campaign), "--out", str(tmp / "camp"), "--workers", "1")
    assert done.returncode in (0, 1), done.stderr
    out["campaign"] = tmp / "camp" / "report.html"
    return out


_CHECKS = """
const width = document.documentElement.clientWidth;
const images = [...document.images].map(i => ({id: i.closest('figure') ? i.closest('figure').id : i.alt.slice(0, 30),
                                               complete: i.complete, natural: i.naturalWidth}));
function scrolls(el) {
  for (let a = el.parentElement; a; a = a.parentElement) {
    const o = getComputedStyle(a).overflowX;
    if (o === 'auto' || o === 'scroll' || o === 'hidden') return a !== document.documentElement && a !== document.body;
  }
  return false;
}
const wide = [...document.body.querySelectorAll('*')].filter(el => {
  const r = el.getBoundingClientRect();
  return r.width > 0 && r.right > width + 1 && !scrolls(el);
}).map(el => el.tagName + (el.id ? '#' + el.id : '') + ' ' + Math.round(el.getBoundingClientRect().right));
return {width: width, scrollWidth: document.documentElement.scrollWidth, images: images, wide: wide.slice(0, 10),
        scripts: document.querySelectorAll('script').length, xss: window.__xss === undefined ? null : window.__xss,
        handlers: [...document.querySelectorAll('*')].filter(el => [...el.attributes].some(a => a.name.startsWith('on'))).length,
        height: document.documentElement.scrollHeight,
        text: document.body.innerText};
"""


@pytest.mark.parametrize("name, n_images", [("highway", 8), ("overtaking", 6), ("campaign", 4)])
def test_the_report_loads_cleanly_in_chromium(browser, pages, name, n_images) -> None:
    SHOTS.mkdir(parents=True, exist_ok=True)
    for width in WIDTHS_PX:
        browser.set_window_size(width, 1000)
        browser.get(pages[name].as_uri())
        browser.get_log("browser")                   # drop what an earlier page logged
        browser.refresh()
        state = browser.execute_script(_CHECKS)
        errors = [e for e in browser.get_log("browser") if e["level"] in ("SEVERE", "ERROR")]
        assert errors == [], errors
        assert len(state["images"]) == n_images, state["images"]
        assert all(i["complete"] and i["natural"] > 0 for i in state["images"]), state["images"]
        assert state["scrollWidth"] <= state["width"], (width, state["scrollWidth"], state["wide"])
        assert state["wide"] == [], (width, state["wide"])
        # markup in the scenario's or the campaign's strings is text: no script ran, no element was made
        assert state["scripts"] == 0 and state["xss"] is None and state["handlers"] == 0
        assert "<script>window.__xss = 1</script>" in state["text"]
        browser.set_window_size(width, min(int(state["height"]) + 40, 30000))
        assert browser.save_screenshot(str(SHOTS / f"{name}-{width}px.png"))
        assert (SHOTS / f"{name}-{width}px.png").stat().st_size > 10_000
