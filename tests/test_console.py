"""The operator's console in a real browser: ``teleseg console --with-robot`` as a process
(the Remote and its web server; a Cloud and an Edge as its child processes, over a real Zenoh
router), Debian's Chromium driven by Playwright.

Held-out 2Dletters demonstrations are drawn as mouse strokes on the canvas at their real speed
(one mouse move per sample, paced on the wall clock). Marked ``live``. The machine is shared:
bounds with margin, never tight timings.
"""

from __future__ import annotations

import asyncio
import json
import os
import re
import shutil
import signal
import threading
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("zenoh")
pytest.importorskip("websockets")
async_api = pytest.importorskip("playwright.async_api")

from teleseg.live.run import Processes  # noqa: E402

pytestmark = pytest.mark.live
ROOT = Path(__file__).resolve().parents[1]
LETTERS = "CLSZ"
N_TRAIN = 8


def chromium_path() -> str | None:
    for name in (os.environ.get("TELESEG_CHROMIUM"), "chromium", "chromium-browser"):
        if name and shutil.which(name):
            return shutil.which(name)
    return None


@pytest.fixture(scope="module")
def letters60():
    from teleseg.data.letters2d import available
    from teleseg.data.sources import load_dataset

    from .conftest import letters_root

    if not available(letters_root()):
        pytest.skip(f"2Dletters not found at {letters_root()} (set TELESEG_DATA)")
    return load_dataset(str(letters_root()), dt=1 / 60)


@pytest.fixture(scope="module")
def bank_file(letters60, tmp_path_factory):
    """Four 2Dletters letters at 60 Hz, 8 demonstrations each, the temperature calibrated by
    cross-validation on them (Gaussian emissions, fitted durations: the cheap calibration)."""
    from teleseg.cloud.bank import save_bank
    from teleseg.cloud.train import TrainConfig, train_bank
    from teleseg.data.dataset import Dataset
    from teleseg.recognition.calibrate import calibrate_temperature

    from .conftest import letters_root

    train = Dataset(letters60.name, {L: letters60[L] for L in LETTERS}).split(N_TRAIN)[0]
    cfg = TrainConfig(n_states=8, max_iter=15)
    bank = train_bank(train, cfg)
    bank.data["spec"] = str(letters_root())
    cal = calibrate_temperature(train, cfg, dofs=(float("inf"),), duration_scales=(1.0,))
    bank = bank.with_calibration(cal)
    path = tmp_path_factory.mktemp("bank") / "bank.tsb"
    save_bank(bank, path)
    return path


def _leftovers(endpoint: str) -> list[int]:
    """Processes whose command line names the router ``endpoint`` (the console's Cloud and
    Edge)."""
    pids = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            cmd = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            continue
        if endpoint in cmd:
            pids.append(int(d.name))
    return pids


class ConsoleProc:
    def __init__(self, tmp: Path, bank: Path):
        self.procs = Processes(tmp)
        self.out = tmp
        self.procs.start("console", "console", "--with-robot", "--bank", str(bank), "--port",
                         "0", "--out", str(tmp / "nodes"), "--record-root", str(tmp / "rec"),
                         "--session", "ct")
        m = None
        end = time.monotonic() + 90
        while m is None:
            self.procs.check()
            assert time.monotonic() < end, self.procs.log_text("console")[-3000:]
            m = re.search(r"open (http://\S+)", self.procs.log_text("console"))
            time.sleep(0.1)
        self.url = m.group(1)
        self.endpoint = re.search(r"router (tcp/\S+)\)", self.procs.log_text("console")).group(1)
        self.first_bank = self.status()["bank"]

    def status(self) -> dict:
        with urllib.request.urlopen(self.url + "status", timeout=30) as r:
            return json.loads(r.read())

    def close(self) -> list[int]:
        self.procs.stop_all(grace=8.0)
        time.sleep(0.3)
        left = _leftovers(self.endpoint)
        for pid in left:
            os.kill(pid, signal.SIGKILL)
        return left


@pytest.fixture(scope="module")
def console(bank_file, tmp_path_factory):
    if chromium_path() is None:
        pytest.skip("no chromium on this machine (CI installs it: apt-get install chromium)")
    c = ConsoleProc(tmp_path_factory.mktemp("console"), bank_file)
    try:
        yield c
    finally:
        left = c.close()
        assert not left, f"the console left processes running: {left}"


class Browser:
    """One Chromium for the module, driven by Playwright's async API on a thread of its own
    (the mouse moves of a stroke are sent at their real times without waiting for each to be
    handled, as a real mouse's are); ``run(coroutine function, *args)`` from a test."""

    def __init__(self):
        self.loop = asyncio.new_event_loop()
        self.thread = threading.Thread(target=self.loop.run_forever, daemon=True)
        self.thread.start()
        self.pw = self.browser = None
        self.call(self._start)

    async def _start(self):
        self.pw = await async_api.async_playwright().start()
        self.browser = await self.pw.chromium.launch(
            executable_path=chromium_path(), headless=True,
            args=["--no-sandbox", "--disable-gpu"])

    async def _stop(self):
        try:
            await self.browser.close()
        finally:
            await self.pw.stop()

    def call(self, fn, *args, timeout=600):
        return asyncio.run_coroutine_threadsafe(fn(*args), self.loop).result(timeout)

    def run(self, fn, *args):
        return self.call(fn, self.browser, *args)

    def close(self):
        try:
            self.call(self._stop, timeout=30)
        finally:
            self.loop.call_soon_threadsafe(self.loop.stop)
            self.thread.join(timeout=5)


@pytest.fixture(scope="module")
def browser(console):
    b = Browser()
    try:
        yield b
    finally:
        b.close()


async def open_page(browser, url):
    page = await browser.new_page(viewport={"width": 1280, "height": 900})
    page.set_default_timeout(90000)  # a shared machine at load 70 took 20 s to load the page
    errors = []
    page.on("pageerror", lambda e: errors.append(f"pageerror: {e}"))
    page.on("console", lambda m: errors.append(f"console: {m.text}") if m.type == "error"
            else None)
    await page.goto(url)
    await page.wait_for_function("window.teleseg && window.teleseg.hello && "
                                 "!window.teleseg.busy", timeout=90000)
    return page, errors


async def draw(page, positions, dt, until=None, shot=None):
    """The left button down at the first sample, one mouse move per sample at its real time
    (Chrome's input pipeline coalesces them as it does a real mouse's), the button up (or, with
    ``until``, stop after that many seconds with the button still down). ``shot``: (seconds,
    path): a screenshot then, the stroke going on."""
    pts = await page.evaluate("(ps) => ps.map(([x, y]) => window.teleseg.toClient(x, y))",
                              np.asarray(positions).tolist())
    cdp = await page.context.new_cdp_session(page)

    def mouse(kind, x, y, buttons):
        return cdp.send("Input.dispatchMouseEvent", {
            "type": kind, "x": x, "y": y, "button": "left", "buttons": buttons,
            "clickCount": 1 if kind != "mouseMoved" else 0})

    await mouse("mouseMoved", *pts[0], 0)
    await mouse("mousePressed", *pts[0], 1)
    t0 = time.perf_counter()
    sent = []
    for k, (x, y) in enumerate(pts[1:], start=1):
        if until is not None and k * dt > until:
            break
        wait = t0 + k * dt - time.perf_counter()
        if wait > 0:
            await asyncio.sleep(wait)
        sent.append(asyncio.ensure_future(mouse("mouseMoved", x, y, 1)))
        if shot is not None and k * dt >= shot[0]:
            sent.append(asyncio.ensure_future(page.screenshot(path=str(shot[1]))))
            shot = None
    await asyncio.gather(*sent)
    if until is None:
        await mouse("mouseReleased", *pts[-1], 0)


async def set_next(page, protocol, scenario, label):
    await page.select_option("#protocol", protocol)
    await page.select_option("#scenario", scenario)
    await page.fill("#label", label)


async def draw_letter(page, letters60, protocol, scenario, label, n, shot=None):
    """Set the next letter's protocol and link, wait until the page is free, draw the held-out
    ``label`` and return the page's ``n``-th session record (1-based)."""
    await set_next(page, protocol, scenario, label)
    await page.wait_for_function("!window.teleseg.busy", timeout=60000)
    await draw(page, letters60[label].pos[N_TRAIN], letters60.dt, shot=shot)
    await page.wait_for_function(f"window.teleseg.records.length >= {n}", timeout=60000)
    return await page.evaluate(f"window.teleseg.records[{n - 1}]")


async def _two_letters(browser, url, letters60):
    page, errors = await open_page(browser, url)
    rec = await draw_letter(page, letters60, "II", "none", "S", 1)
    print("letter S, II:", rec)
    assert rec["protocol"] == "II" and rec["how"] == "done"
    assert rec["executed_letter"] == "S"
    assert (await page.inner_text("#commit")).startswith("S at ")
    assert await page.evaluate("window.teleseg.robot.length") > 60  # ~3 s of 30 Hz ticks
    assert 2.5 < rec["operator_finish_s"] < 4.5  # 200 samples at 60 Hz: 3.3 s
    assert rec["completion_lag_s"] is not None and rec["completion_lag_s"] < 1.0
    # committed at ~7 % of the letter: the rest is the bank's S synthesized, not the operator's
    # (1.4-3.3 cm measured over runs on a letter ~20 cm tall)
    assert rec["spatial_error_cm"] < 5.0

    rec = await draw_letter(page, letters60, "direct", "dallas-tokyo", "L", 2)
    print("letter L, direct over dallas-tokyo:", rec)
    assert rec["protocol"] == "direct" and rec["scenario"] == "dallas-tokyo"
    # one way 71.5 ms: direct teleoperation finishes about that much after the operator
    assert 0.04 < rec["mean_delay_s"] < 0.3
    assert rec["completion_lag_s"] > 0.03
    delay = await page.evaluate("window.teleseg.delay")
    assert 0.04 < delay < 0.3, delay  # measured on the robot's state stream
    assert await page.locator("#rows tbody tr").count() == 2

    # Protocol II over a 0.5 s link each way: the robot finishes the letter itself
    rec = await draw_letter(page, letters60, "II", "paper-0.5", "Z", 3)
    print("letter Z, II over paper-0.5:", rec)
    assert rec["executed_letter"] == "Z" and rec["scenario"] == "paper-0.5"
    assert 0.45 < rec["mean_delay_s"] < 0.7
    assert rec["hidden_latency_s"] > 0.25  # most of the delay hidden
    assert 0.45 < await page.evaluate("window.teleseg.delay") < 0.7
    assert 2.5 < rec["operator_finish_s"] < 4.5

    # the README's screenshot, in the middle of one more such letter (capturing it holds up
    # the page's input on a loaded machine: this letter is not measured)
    shot = ROOT / "docs" / "console.png"
    shot.parent.mkdir(exist_ok=True)
    await draw_letter(page, letters60, "II", "paper-0.5", "C", 4, shot=(2.2, shot))
    assert shot.stat().st_size > 10_000
    assert errors == [], errors
    await page.close()


def test_draw_letters_robot_finishes_them(console, browser, letters60):
    """Three held-out letters, Protocol II, direct over dallas-tokyo, II over 0.5 s each way:
    the page shows the right letter committed and executed, the robot's trace arriving, the
    measured delay, each letter's row; no JavaScript error; the screenshot of the README
    (docs/console.png, in the middle of the third letter)."""
    browser.run(_two_letters, console.url, letters60)


async def _close_tab(browser, console, letters60):
    page, errors = await open_page(browser, console.url)
    await set_next(page, "direct", "none", "C")
    await draw(page, letters60["C"].pos[N_TRAIN], letters60.dt, until=1.2)
    assert errors == [], errors
    t_close = time.monotonic()
    await page.close()
    end = t_close + 5.0
    while True:
        s = console.status()
        r = s["robot"]
        if r and r["phase"] == "stopped" and np.linalg.norm(r["velocity"]) < 1e-3:
            break
        assert time.monotonic() < end, s
        await asyncio.sleep(0.02)
    took = time.monotonic() - t_close
    print(f"robot at rest, stopped, {took:.2f} s after the tab closed")
    assert took < 3.0  # deadman 0.3 s, braking, the status poll: 2 s on a machine at load 20
    log = (console.out / "nodes" / "edge.log").read_text()
    assert "deadman" in log, log[-2000:]
    page2, errors2 = await open_page(browser, console.url)  # the console goes on
    await page2.close()
    assert errors2 == []


def test_closing_the_tab_stops_the_robot(console, browser, letters60):
    """The tab closes in the middle of a letter (the button still down, direct
    teleoperation): nothing more is sent, the Edge's deadman brakes the robot; it is at rest,
    in the phase 'stopped', within a bound; a new page can draw again."""
    browser.run(_close_tab, console, letters60)


async def _teach(browser, console, letters60):
    from teleseg.data.folder import read_csv_demo

    page, errors = await open_page(browser, console.url)
    await page.check("#recmode")
    await page.fill("#reclabel", "B")
    d = letters60["B"]  # not in the bank: a new motion
    # a click is not a take
    await draw(page, d.pos[0][:1].repeat(2, 0), letters60.dt)
    await page.wait_for_function("window.teleseg.rec.last && !window.teleseg.rec.last.ok")
    assert "single point" in (await page.evaluate("window.teleseg.rec.last.text"))
    for i in range(4):
        await draw(page, d.pos[i], letters60.dt)
        await page.wait_for_function(f"window.teleseg.rec.n === {i + 1}", timeout=60000)
    saved_before = list((console.out / "rec").glob("B/*.csv"))
    assert saved_before == []  # nothing saved before the send
    await page.click("#recsend")
    await page.wait_for_function("window.teleseg.rec.teach && "
                                 "['done', 'error'].includes(window.teleseg.rec.teach.state)",
                                 timeout=180000)
    teach = await page.evaluate("window.teleseg.rec.teach")
    print("teach:", teach)
    assert teach["state"] == "done", teach
    files = sorted((console.out / "rec").glob("B/*.csv"))
    assert len(files) == 4
    for f in files:
        raw = read_csv_demo(f)
        assert raw.t is not None and raw.pen is not None and len(raw.pos) > 100
    labels = await page.evaluate("window.teleseg.hello.labels")
    assert sorted(labels) == sorted(LETTERS + "B")
    s = console.status()
    assert s["bank"] != console.first_bank
    # the Cloud announces the new bank only (a node that joins now takes it up)
    from teleseg.net import keys
    from teleseg.net.zenoh_transport import Node, make_config
    from teleseg.sim.clock import WallClock

    with Node(make_config("client", console.endpoint), WallClock(origin=0.0), "probe") as z:
        announced = {keys.sha_of_cloud_key(k) for k in z.alive(keys.cloud_alive_any())}
    assert announced == {s["bank"]}
    # drawn again (a demonstration none of the takes was), recognized and executed
    await page.uncheck("#recmode")
    await set_next(page, "II", "none", "B")
    await page.wait_for_function("!window.teleseg.busy", timeout=60000)
    await draw(page, d.pos[N_TRAIN], letters60.dt)
    n = await page.evaluate("window.teleseg.records.length")
    await page.wait_for_function(f"window.teleseg.records.length > {n}", timeout=60000)
    rec = await page.evaluate("window.teleseg.records.at(-1)")
    print("taught B, II:", rec)
    assert rec["letter"] == "B" and rec["executed_letter"] == "B" and rec["how"] == "done"
    assert "now using bank" in (console.out / "nodes" / "edge.log").read_text()
    assert errors == [], errors
    await page.close()


def test_record_a_new_label_retrain_recognize(console, browser, letters60):
    """Record mode: a click is refused, four takes of a new label (held-out 2Dletters B, not
    in the bank) are drawn, saved in the folder format only on send, the Cloud retrains and
    serves a new bank, the Edge and the console switch to it (hash checked), and a fifth B is
    recognized and executed."""
    browser.run(_teach, console, letters60)
