"""The report pages: offline, complete, and drawn in headless Chromium (arm, overlays, animation).

The browser part needs Debian's ``chromium`` (CI installs it) and skips without it. Colours:
the arm's orange link is the model's ``0.95 0.45 0.08`` (models/t3_776.urdf); the overlays use
:mod:`qfb_drake.systems.task_overlay`' colours. Lit surfaces change brightness, not hue, so pixels are told
apart by hue bands rather than exact values.
"""

from __future__ import annotations

import re
import time
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest

from qfb_drake import SimulationConfig
from qfb_drake.output.report import write_experiment_report
from qfb_drake.output.run_folder import run_to_folder
from qfb_drake.output.replay import start_meshcat

from browser import Browser, chromium_available, decode_png

DURATION = 3.0


class _Links(HTMLParser):
    def __init__(self):
        super().__init__()
        self.links: list[str] = []

    def handle_starttag(self, tag, attrs):
        for name, value in attrs:
            if name in ("src", "href") and value:
                self.links.append(value)


def links(page: Path) -> list[str]:
    parser = _Links()
    parser.feed(page.read_text())
    return parser.links


@pytest.fixture(scope="module")
def run_folder(tmp_path_factory):
    folder = tmp_path_factory.mktemp("run")
    result = run_to_folder(SimulationConfig(duration=DURATION), folder, "run", "section V, 3 s",
                           meshcat=start_meshcat(), progress=False)
    assert result.completed
    return folder, result


def test_run_page_has_every_part_and_no_network_resource(run_folder):
    folder, result = run_folder
    page = folder / "index.html"
    assert result.extras["files"]["report"] == page
    text = page.read_text()
    for needed in ("run_replay.html", "run.png", "Final and peak values", "Configuration",
                   "Health", "offset_angle_deg: 90.0"):
        assert needed in text, needed
    for link in links(page):  # every resource is a file beside the page
        assert not re.match(r"^[a-z]+:|^//", link), link
        assert (folder / link).exists(), link
    # The run's own health record (qfb_drake.run.health), its summary line as the status.
    import html

    assert f"<p class=\"warn\"><b>{html.escape(result.health.summary_line())}</b></p>" in text  # 3 s: not converged
    # The table's final ‖δq‖ is the log's last sample.
    assert f"{result['dq_norm'][-1]:.4g}" in text
    # The replay page loads nothing from outside either (its scripts are inline).
    replay = (folder / "run_replay.html").read_text()
    assert not re.search(r"<(script|link|img)[^>]+(src|href)=\"(https?:)?//", replay)


def test_experiment_page(tmp_path):
    (tmp_path / "a.png").write_bytes(b"\x89PNG\r\n\x1a\n")
    page = write_experiment_report(tmp_path, "An experiment", {"results": [
        {"case": "x", "value": 1.23456789, "inf": float("inf")}]}, [tmp_path / "a.png"],
        text="First paragraph.\n\nSecond.")
    text = page.read_text()
    assert "<img src=\"a.png\"" in text and "1.235" in text and "∞" in text
    assert text.count("<p>") == 2
    with pytest.raises(ValueError, match="not inside"):
        write_experiment_report(tmp_path, "x", {}, [Path("/elsewhere.png")])


def _fraction(image: np.ndarray, test) -> float:
    r, g, b = (image[..., i].astype(int) for i in range(3))
    return float(np.mean(test(r, g, b)))


ORANGE_ARM = lambda r, g, b: (r > 120) & (r - g > 60) & (g - b > 20)  # noqa: E731
MAGENTA_PATH = lambda r, g, b: (r > 100) & (b > 100) & (r - g > 60) & (b - g > 60)  # noqa: E731
YELLOW_ARROW = lambda r, g, b: (r > 120) & (g > 0.8 * r) & (g < 1.02 * r) & (b < 0.35 * r)  # noqa: E731


@pytest.mark.skipif(not chromium_available(), reason="needs Debian's chromium (/usr/bin/chromium)")
def test_report_page_renders_the_arm_overlays_and_animation(run_folder):
    folder, _ = run_folder
    with Browser(width=1000, height=900) as browser:
        browser.open(folder / "index.html")
        frame = browser.frame_context()
        browser.wait_until("typeof viewer !== 'undefined' && viewer.animator.duration > 0",
                           context=frame)
        assert browser.evaluate("viewer.animator.duration", context=frame) == pytest.approx(
            DURATION, abs=1 / 32)
        browser.evaluate("document.querySelector('iframe').scrollIntoView(); 0")
        box = browser.evaluate("(() => { const r = document.querySelector('iframe')"
                               ".getBoundingClientRect(); return [r.left, r.top, r.right, r.bottom]; })()")
        x0, y0, x1, y1 = (int(round(v)) for v in box)
        shots = {}
        for t in (0.0, DURATION):  # drive the time slider (Animations > default > time)
            browser.evaluate(f"viewer.animator.pause(); viewer.animator.time_scrubber.setValue({t}); 0",
                             context=frame)
            assert browser.evaluate("viewer.animator.time", context=frame) == pytest.approx(t)
            time.sleep(0.5)
            shots[t] = decode_png(browser.screenshot())[y0 + 2:y1 - 2, x0 + 2:x1 - 2]
        errors = browser.errors()
    assert not errors, errors
    start, end = shots[0.0], shots[DURATION]
    assert _fraction(start, ORANGE_ARM) > 0.01  # the arm's orange links
    assert _fraction(start, MAGENTA_PATH) > 5e-5  # the desired path (a 1-pixel line)
    assert _fraction(start, YELLOW_ARROW) > 1e-4  # the error arrow, ‖δq‖ = 0.71 at t = 0
    # The arm moves between the two times: the orange pixels are not the same ones.
    orange0, orange1 = ORANGE_ARM(*(start[..., i].astype(int) for i in range(3))), \
        ORANGE_ARM(*(end[..., i].astype(int) for i in range(3)))
    assert np.mean(orange0 != orange1) > 0.005
    assert np.mean(np.any(start != end, axis=2)) > 0.01


class _Health:
    """The interface of qfb_drake.run.health.RunHealth that the page reads."""

    def __init__(self, status, warnings):
        self.status, self._warnings = status, warnings

    def summary_line(self):
        return f"{self.status} | peak ‖e_p‖ 0.02 m"

    def to_dict(self):
        import json

        return {"status": self.status, "warnings": json.dumps(self._warnings), "ticks": 3000,
                "peak_position_error": 0.02}


def test_run_page_shows_a_health_record(run_folder):
    from qfb_drake.output.report import write_run_report

    folder, result = run_folder
    page = write_run_report(folder, result, "run", "t", health=_Health(
        "completed with warnings: joint 1 past its limit", ["joint 1 past its limit by 0.1 rad"]),
        page="health.html")
    text = page.read_text()
    assert "<p class=\"warn\"><b>completed with warnings: joint 1 past its limit | peak" in text
    assert "<li class=\"warn\">joint 1 past its limit by 0.1 rad</li>" in text
    assert "<td class=\"name\">peak_position_error</td><td>0.02</td>" in text
    ok = write_run_report(folder, result, "run", "t", health=_Health("completed", []),
                          page="ok.html").read_text()
    assert "<p class=\"ok\">" in ok and "<li" not in ok.split("Health")[1].split("Replay")[0]


def test_the_page_top_status_is_the_health_verdict(run_folder):
    """The 3 s run completed but has not converged (φ 68° of 90°): its page says so at the top
    in the warning colour, not a green 'completed'; a stopped run is red."""
    from qfb_drake.output.report import write_run_report

    folder, result = run_folder
    top = (folder / "index.html").read_text().split("<h2>")[0]
    assert result.health.status.startswith("completed with warnings: not converged")
    assert f"<p class=\"warn\"><b>{result.health.status}</b>" in top and "class=\"ok\"" not in top
    stopped = write_run_report(folder, result, "run", "t", page="stopped.html", health=_Health(
        "stopped at t = 0.2 s: hand Jacobian is singular", [])).read_text().split("<h2>")[0]
    assert "<p class=\"fail\"><b>stopped at t = 0.2 s" in stopped


def test_run_page_shows_the_configuration_as_a_user_writes_it(tmp_path):
    """Drake's YAML tags a q0 mapping ``!dict`` (``_tag`` in plain data); the page shows the
    mapping plain, and what it shows reads back as the same configuration."""
    import html

    import yaml

    from qfb_drake.run.config import from_dict

    config = SimulationConfig(duration=0.05, q0={"joint1": 0.1, "joint3": -0.4})
    run_to_folder(config, tmp_path, "run", "q0 by name", replay=False, progress=False)
    text = (tmp_path / "index.html").read_text()
    block = html.unescape(re.search(r"<h2>Configuration</h2>\s*<pre>(.*?)</pre>", text, re.S).group(1))
    assert "_tag" not in block and "!dict" not in block
    shown = yaml.safe_load(block)
    assert shown["q0"] == {"joint1": 0.1, "joint3": -0.4}
    assert from_dict(shown).q0 == config.q0 and from_dict(shown).duration == config.duration


def test_write_table_takes_every_column_and_prints_whole_numbers_whole(tmp_path):
    """output.analysis.write_table: the columns of every row (a missing cell empty, in the CSV
    and the markdown), integers whole under the default ``.4g`` (10080, not 1.008e+04), floats
    with it, bools as yes/no, NaN as —."""
    import csv

    from qfb_drake.output.analysis import write_table

    text = write_table([dict(runs=10080, angle=3.14159265), dict(runs=5, kept=True, angle=float("nan"))],
                       tmp_path, "t")
    assert text.splitlines()[0] == "| runs | angle | kept |"
    assert text.splitlines()[2:] == ["| 10080 | 3.142 |  |", "| 5 | — | yes |"]
    rows = list(csv.DictReader(open(tmp_path / "t.csv")))
    assert rows[0] == {"runs": "10080", "angle": "3.14159265", "kept": ""} and rows[1]["kept"] == "True"
