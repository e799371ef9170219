"""The dashboard in a real browser (Debian's chromium, headless, driven by selenium through chromedriver).

It shows the rows of a known run, follows rows added to the historian, and refuses a write without
the password (nothing inserted) while one with it inserts a request. Screenshots go to
$PBRLAB_SCREENSHOTS when set, else to the test's tmp_path.
"""

from __future__ import annotations

import os
import shutil
import time
from pathlib import Path

import pytest

from pbrlab.live.requests import history, mark_done, pending

from .conftest import PASSWORD, N, alarms_of, tick

CHROMIUM = os.environ.get("PBRLAB_CHROMIUM", "/usr/bin/chromium")
CHROMEDRIVER = os.environ.get("PBRLAB_CHROMEDRIVER", "/usr/bin/chromedriver")
WAIT_S = 15.0


@pytest.fixture(scope="module")
def browser():
    """Headless chromium; the test FAILS (never skips) when the browser or its driver is missing."""
    for name, path in (("chromium", CHROMIUM), ("chromedriver", CHROMEDRIVER)):
        if not (Path(path).is_file() and os.access(path, os.X_OK)) and shutil.which(path) is None:
            pytest.fail(f"{name} not found at {path}: install Debian's chromium and chromium-driver "
                        "(apt-get install chromium chromium-driver), or set PBRLAB_CHROMIUM / PBRLAB_CHROMEDRIVER")
    from selenium import webdriver
    from selenium.webdriver.chrome.options import Options
    from selenium.webdriver.chrome.service import Service

    opts = Options()
    opts.binary_location = CHROMIUM
    for arg in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage", "--window-size=1400,1300",
                "--no-first-run", "--disable-extensions", "--disable-background-networking"):
        opts.add_argument(arg)
    driver = webdriver.Chrome(service=Service(CHROMEDRIVER), options=opts)
    driver.set_page_load_timeout(WAIT_S)
    driver.set_script_timeout(WAIT_S)
    yield driver
    driver.quit()


@pytest.fixture
def shots(tmp_path) -> Path:
    folder = Path(os.environ.get("PBRLAB_SCREENSHOTS") or tmp_path)
    folder.mkdir(parents=True, exist_ok=True)
    return folder


def wait_for(what, description: str, timeout: float = WAIT_S):
    """Poll ``what()`` until it is truthy (bounded), returning its value; fail naming ``description``."""
    end = time.monotonic() + timeout
    while True:
        value = what()
        if value:
            return value
        if time.monotonic() > end:
            pytest.fail(f"the page did not show {description} within {timeout} s")
        time.sleep(0.05)


def text(driver, css: str) -> str:
    """The rendered text of the first element matching ``css`` (read in the page: never a stale element)."""
    return row_texts(driver, css)[0]


def row_texts(driver, css: str) -> list[str]:
    """The rendered texts of every element matching ``css``, read in one script ("" for one not rendered).

    The page rebuilds its tables on every event; looking an element up and then asking for its text are two
    driver calls, between which the row may be replaced (StaleElementReferenceException, seen in CI). As
    selenium's ``.text``, a hidden element reads as "" (``innerText`` alone would give its text).
    """
    return driver.execute_script(
        r"return [...document.querySelectorAll(arguments[0])].map(e => e.checkVisibility() ? "
        r"e.innerText.replace(/\s+/g, ' ').trim() : '')", css)


def sample_rows(driver) -> list[dict[str, str]]:
    """The table of last samples: one dict per row, column -> the cell's full value (data-value)."""
    names = ["k", "t", "y", "y_ref", "D_asked", "D_applied", "q0", "verdict", "mode", "response"]
    cells = driver.execute_script(
        "return [...document.querySelectorAll('#samples tbody tr')].map(tr => [...tr.cells].map(c => c.dataset.value))")
    return [dict(zip(names, r)) for r in cells]


def assert_samples(driver, last_k: int) -> None:
    rows = sample_rows(driver)
    assert [int(r["k"]) for r in rows] == list(range(last_k, last_k - 20, -1))  # newest first, 20 shown
    for r in rows:
        want = tick(int(r["k"]))
        for name in ("t", "y", "y_ref", "D_asked", "D_applied", "q0"):
            assert float(r[name]) == getattr(want, name), (r["k"], name)
        assert (r["verdict"], r["mode"], r["response"]) == (want.verdict, want.mode, want.response)
    cls = driver.execute_script("return [...document.querySelectorAll('#samples tbody tr')]"
                                ".map(tr => tr.cells[7].className)")
    assert cls == ["verdict-good" if tick(int(r["k"])).verdict == "good" else "verdict-bad" for r in rows]


def chart_points(driver) -> list[int]:
    return driver.execute_script("return [...document.querySelectorAll('.chart')].map(c => Number(c.dataset.points))")


def send(driver, action: str, value: str, *, who: str, password: str) -> int:
    for css, v in (("#op-who", who), ("#op-password", password)):
        el = driver.find_element("css selector", css)
        el.clear()
        el.send_keys(v)
    driver.execute_script("document.getElementById('op-result').dataset.status = ''")
    if action == "mode":
        driver.find_element("css selector", f"#op-mode option[value='{value}']").click()
        driver.find_element("css selector", "#op-send-mode").click()
    else:
        el = driver.find_element("css selector", "#op-reference")
        el.clear()
        el.send_keys(value)
        driver.find_element("css selector", "#op-send-reference").click()
    status = wait_for(lambda: driver.execute_script("return document.getElementById('op-result').dataset.status"),
                      "the answer to the request")
    return int(status)


def test_page_shows_the_run_follows_it_and_guards_writes(browser, dashboard, run, shots):
    d = browser
    d.get(dashboard.url)
    wait_for(lambda: text(d, "#n-ticks") == str(N), f"the {N} ticks of the run")
    assert text(d, "#status") == "live"
    assert "light-step" in text(d, "#run") and "model-free" in text(d, "#run")
    assert_samples(d, N - 1)
    assert chart_points(d) == [N, N, N, N]
    assert d.execute_script("return window.pbrlabDashboard.chartLength()") == N
    y = d.execute_script("return window.pbrlabDashboard.charts.x.data[2]")
    assert y == [tick(k).y for k in range(N)]
    n_alarms = sum(len(alarms_of(k)) for k in range(N))
    assert len(row_texts(d, "#alarms tbody tr")) == n_alarms
    assert "refused by the gate" in text(d, "#alarms tbody tr:first-child")
    audit = row_texts(d, "#audit tbody tr")
    assert len(audit) == 2 and "ann reference 0.3000 0.3200" in audit[0] and "start" in audit[1]
    assert not d.find_element("css selector", "#operator").get_attribute("hidden")
    # a run without the extra sensors and the LED draws the incident light only, and no oxygen chart
    assert d.execute_script("return document.getElementById('chart-q').dataset.shown") == "q0"
    assert d.find_element("css selector", "#chart-o").get_attribute("hidden") is not None
    d.save_screenshot(str(shots / "dashboard-run.png"))

    # the runtime goes on: five more ticks (one an outlier, with its alarm) appear without a reload
    for k in range(N, N + 5):
        run.record(tick(k), state=None, alarms=alarms_of(k))
    wait_for(lambda: text(d, "#n-ticks") == str(N + 5), "the 5 new ticks")
    assert_samples(d, N + 4)
    assert chart_points(d) == [N + 5] * 4
    assert len(row_texts(d, "#alarms tbody tr")) == n_alarms + sum(
        len(alarms_of(k)) for k in range(N, N + 5))
    assert text(d, "#last-k") == str(N + 4)
    d.save_screenshot(str(shots / "dashboard-updated.png"))

    # a write without the password, or with a wrong one, is refused and inserts nothing
    assert send(d, "mode", "manual", who="mallory", password="") == 401
    assert send(d, "reference", "0.5", who="mallory", password=PASSWORD + "!") == 401
    assert "refused (401)" in text(d, "#op-result")
    assert history(run.path) == []
    d.save_screenshot(str(shots / "dashboard-refused.png"))

    # with the password: one request each, pending for the runtime, shown on the page, closed by it
    assert send(d, "reference", "0.5", who="ann", password=PASSWORD) == 201
    assert send(d, "mode", "manual", who="ann", password=PASSWORD) == 201
    assert [(r.who, r.action, r.value) for r in pending(run.path)] == [
        ("ann", "reference", 0.5), ("ann", "mode", "manual")]
    mark_done(run.path, [1], "applied at k=12")
    wait_for(lambda: [r.split()[-1] for r in row_texts(d, "#requests tbody tr")]
             == ["pending", "k=12"], "the requests, one pending and one applied")
    d.save_screenshot(str(shots / "dashboard-requests.png"))


def test_read_only_page(browser, readonly_dashboard, run, shots):
    d = browser
    d.get(readonly_dashboard.url)
    wait_for(lambda: text(d, "#n-ticks") == str(N), f"the {N} ticks of the run")
    assert d.find_element("css selector", "#operator").get_attribute("hidden") is not None
    assert "Read-only" in text(d, "#readonly")
    # even a request made by hand from the page is refused, and nothing is inserted
    status = d.execute_async_script(
        "const done = arguments[0]; fetch('/api/request', {method: 'POST', headers: {'Content-Type': "
        "'application/json'}, body: JSON.stringify({who: 'ann', action: 'mode', value: 'manual', password: "
        f"'{PASSWORD}'}})}}).then(r => done(r.status), e => done(String(e)));")
    assert status == 403 and history(run.path) == []
    d.save_screenshot(str(shots / "dashboard-read-only.png"))


def test_header_placeholders_and_stopped_after_the_controller_exited(browser, tmp_path, shots):
    """Issue 16, item 7: a setting the historian lacks reads "... not recorded" (before: "?"), and the status
    says "stopped" once the runtime closed the historian (before: "live" for ever)."""
    from pbrlab.dashboard import start_dashboard
    from pbrlab.live.historian import Historian

    h = Historian(tmp_path / "bare.sqlite", meta={"Ts": 0.1})
    for k in range(3):
        h.record(tick(k), state=None)
    try:
        with start_dashboard(h.path, poll=0.05) as dash:
            d = browser
            d.get(dash.url)
            wait_for(lambda: row_texts(d, "#n-ticks") == ["3"], "the 3 ticks of the run")
            header = text(d, "#run")
            assert "scenario not recorded" in header and "controller not recorded" in header and "?" not in header
            wait_for(lambda: text(d, "#status") == "live", "live while the runtime holds the historian")
            h.close()
            wait_for(lambda: text(d, "#status").startswith("stopped"), "stopped once the runtime closed it")
            assert d.execute_script("return document.getElementById('status').dataset.state") == "stopped"
            d.save_screenshot(str(shots / "dashboard-stopped.png"))
    finally:
        h.close()


def test_the_page_finishes_loading_with_the_stream_open(readonly_dashboard, tmp_path):
    """Issue 16, item 7: the page follows the run by short polls, so a headless screenshot with a virtual time
    budget ends (before: its EventSource, a request that never ends, held chromium's virtual time, which waited for
    ever; opening it after the load event was not enough). The 90 s limit is only a hang guard; chromium needs a
    few seconds."""
    import subprocess

    shot = tmp_path / "budget.png"
    p = subprocess.run([CHROMIUM, "--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
                        "--no-first-run", "--disable-extensions", "--window-size=1200,900",
                        "--virtual-time-budget=3000", f"--screenshot={shot}", readonly_dashboard.url],
                       capture_output=True, text=True, timeout=90, stdin=subprocess.DEVNULL)
    assert p.returncode == 0, p.stderr[-1500:]
    assert shot.is_file() and shot.stat().st_size > 1000


def test_the_reference_is_sent_as_a_number(browser, dashboard, run):
    """The page sends the reference field as a JSON number (the server refuses a string since issue 16)."""
    d = browser
    d.get(dashboard.url)
    wait_for(lambda: row_texts(d, "#n-ticks") == [str(N)], f"the {N} ticks of the run")
    assert send(d, "reference", "0.45", who="ann", password=PASSWORD) == 201
    assert [(r.action, r.value) for r in pending(run.path)] == [("reference", 0.45)]
    assert send(d, "reference", "", who="ann", password=PASSWORD) == 400     # empty: null, refused


def test_the_auto_button_gives_the_reference_back_to_the_runtime(browser, dashboard, run, shots):
    """The "reference: auto" button sends the string "auto" (pbrlab.live.runtime.OperatorAction gives up the
    operator's reference), with the name and password like the other requests; without the password nothing."""
    d = browser
    d.get(dashboard.url)
    wait_for(lambda: row_texts(d, "#n-ticks") == [str(N)], f"the {N} ticks of the run")
    for css, v in (("#op-who", "ann"), ("#op-password", PASSWORD + "!")):
        el = d.find_element("css selector", css)
        el.clear()
        el.send_keys(v)

    def click_auto() -> int:
        d.execute_script("document.getElementById('op-result').dataset.status = ''")
        d.find_element("css selector", "#op-reference-auto").click()
        return int(wait_for(lambda: d.execute_script("return document.getElementById('op-result').dataset.status"),
                            "the answer to the request"))

    assert click_auto() == 401 and pending(run.path) == []
    el = d.find_element("css selector", "#op-password")
    el.clear()
    el.send_keys(PASSWORD)
    assert send(d, "reference", "0.45", who="ann", password=PASSWORD) == 201
    assert click_auto() == 201
    assert [(r.who, r.action, r.value) for r in pending(run.path)] == [("ann", "reference", 0.45),
                                                                        ("ann", "reference", "auto")]
    assert "reference = auto" in text(d, "#op-result")
    d.save_screenshot(str(shots / "dashboard-reference-auto.png"))


def test_the_back_light_the_oxygen_rate_and_the_led_are_drawn_when_recorded(browser, tmp_path, shots):
    """Issue 19 items 1 and 3: a run that recorded G(L), the oxygen rate and the LED light shows them (the light
    chart's series, the oxygen chart), each point the historian's value; one that did not, not (test above)."""
    from dataclasses import replace

    from pbrlab.dashboard import start_dashboard
    from pbrlab.live.historian import Historian

    n = 6
    rows = [replace(tick(k), light_back=40.0 + k, oxygen_rate=1e-4 * (k + 1), q_led_asked=300.0 + 10 * k,
                    q_led_applied=300.0 + 5 * k) for k in range(n)]
    h = Historian(tmp_path / "led.sqlite", meta={"Ts": 0.1})
    try:
        for r in rows:
            h.record(r, state=None)
        with start_dashboard(h.path, poll=0.05) as dash:
            d = browser
            d.get(dash.url)
            wait_for(lambda: row_texts(d, "#n-ticks") == [str(n)], f"the {n} ticks of the run")
            shown = d.execute_script("return document.getElementById('chart-q').dataset.shown")
            assert shown == "q0,G(L) back,LED asked,LED applied"
            assert d.find_element("css selector", "#chart-o").get_attribute("hidden") is None
            q = d.execute_script("return window.pbrlabDashboard.charts.q.data")
            o = d.execute_script("return window.pbrlabDashboard.charts.o.data[1]")
            for i, name in enumerate(("q0", "light_back", "q_led_asked", "q_led_applied"), start=1):
                assert q[i] == [getattr(r, name) for r in rows], name
            assert o == [r.oxygen_rate for r in rows]
            d.save_screenshot(str(shots / "dashboard-led.png"))
    finally:
        h.close()
