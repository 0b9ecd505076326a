"""The console in real Chromium against a running pair (lockstep: paced by the exchange, so a
loaded host slows the pair down instead of faulting it).

Run inside an isolated namespace (the test does): ``scenario_console_browser.py OUT``.
Starts `uwarm-hil monitor`, the controller (waiting in READY) and the plant, all with one
operator key, and a bus observer of its own; then, in headless Chromium through DevTools:
the page without the token (refused), with it (loads, plots update), ENABLE from the panel
(authenticated by the server's key), a screenshot, ESTOP from the panel.  Prints one JSON
object: what the page showed, the commands' verdicts, the ESTOP click's time and the bus
time of the first zero-torque frame after it, the page's console errors.
"""

from __future__ import annotations

import asyncio
import base64
import json
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import aiohttp
import can

sys.path.insert(0, str(Path(__file__).parent))
from cdp import Page, start_chromium  # noqa: E402
from scenario_support import BUS, keyed_scenario, stop_processes  # noqa: E402

from uwarm_common.codec import load_codec  # noqa: E402
from uwarm_hil.bus.monitor import LiveMonitor  # noqa: E402

PY = sys.executable


class Observer(can.Listener):
    """Our own passive node: the controller's state and every torque frame's bus time."""

    def __init__(self) -> None:
        self.monitor = LiveMonitor(load_codec())
        self.torques: list[tuple[float, float, float, bool]] = []

    def on_message_received(self, msg: can.Message) -> None:
        self.monitor(msg)
        if msg.arbitration_id == self.monitor.streams.torque_id:
            tq = self.monitor.streams.torque
            if tq.counter >= 0:
                self.torques.append((msg.timestamp, tq.tau1, tq.tau2, tq.enable))


def wait(pred: Any, what: str, timeout: float = 90.0) -> None:
    end = time.monotonic() + timeout
    while not pred():
        if time.monotonic() > end:
            raise TimeoutError(f"timed out waiting for {what}")
        time.sleep(0.01)


async def browse(port: int, url: str, out: Path, obs: Observer, result: dict[str, Any]
                 ) -> None:
    async with aiohttp.ClientSession() as session:
        page = await Page.open(session, port)
        await page.goto(url.split("?")[0])
        result["without_token"] = await page.eval("document.body.innerText")
        page.errors.clear()  # the refused page's own 403 is expected
        await page.goto(url)
        await page.wait_for("window.__updates > 3", "the page's first updates")
        await page.wait_for("document.getElementById('state').textContent == 'READY'",
                            "READY on the page")
        result["key_label"] = await page.eval("document.getElementById('key').textContent")
        await page.eval("document.querySelector('[data-cmd=enable]').click()")
        cmd = await page.wait_for("window.__lastCommand", "ENABLE's verdict", 30)
        result["enable"] = cmd
        await page.wait_for("document.getElementById('state').textContent == 'ACTIVE'",
                            "ACTIVE on the page")
        n0 = await page.eval("plots[3].data[0].length")
        await page.wait_for(f"plots[3].data[0].length > {n0} + 30 && "
                            "plots[3].data[1].slice(-30).some((v) => v !== null && v != 0)",
                            "torque points on the plot")
        result["points"] = {"before": n0, "after": await page.eval("plots[3].data[0].length")}
        await asyncio.sleep(1.0)  # a second more of motion on the plots for the picture
        shot = await page.call("Page.captureScreenshot", format="png")
        (out / "console.png").write_bytes(base64.b64decode(shot["data"]))
        await page.eval("window.__lastCommand = null")
        result["click_at"] = await page.eval(
            "(() => { const t = (performance.timeOrigin + performance.now()) / 1000;"
            " document.getElementById('estop').click(); return t; })()")
        result["estop"] = await page.wait_for("window.__lastCommand", "ESTOP's verdict", 30)
        await page.wait_for("document.getElementById('state').textContent == 'ESTOP'",
                            "ESTOP on the page")
        wait(lambda: obs.monitor.state == "ESTOP", "ESTOP on the bus", 30)
        result["errors"] = list(page.errors)
        result["updates"] = await page.eval("window.__updates")
        result["lateness"] = await page.eval("window.__hist")
        await page.goto("about:blank")  # the tab's next page: no reconnects to this console
        await page.close()


async def browse_replay(port: int, url: str, result: dict[str, Any]) -> None:
    """The recorded bus in the same page: the panel hidden, pause, one step, 10x to the end
    (the log ends in ESTOP)."""
    async with aiohttp.ClientSession() as session:
        page = await Page.open(session, port)
        await page.goto(url)
        await page.wait_for("window.__replay && window.__replay.at_s > 0.2", "the replay")
        result["panel_hidden"] = await page.eval("document.getElementById('panel').hidden")
        await page.eval("document.getElementById('pause').click()")
        at = await page.wait_for("window.__replay.paused && window.__replay.at_s",
                                 "the replay paused")
        await page.eval("document.getElementById('step').click()")
        await page.wait_for("document.getElementById('pause').textContent == 'resume'",
                            "the page paused by the step")
        result["stepped_s"] = await page.wait_for(
            f"window.__replay.paused && window.__replay.at_s > {at} && "
            f"window.__replay.at_s - {at}", "one step")
        await page.eval("(() => { const s = document.getElementById('speed'); s.value = '10';"
                        " s.dispatchEvent(new Event('change')); })()")
        await page.eval("document.getElementById('pause').click()")
        result["replay_end"] = await page.wait_for("window.__replay.done && window.__replay",
                                                   "the replay played out", 120)
        await page.wait_for("document.getElementById('state').textContent == 'ESTOP'",
                            "the log's ESTOP on the page")
        result["replay_torque_points"] = await page.eval(
            "plots[3].data[1].filter((v) => v !== null).length")
        result["replay_errors"] = list(page.errors)
        await page.close()


def main() -> int:
    out = Path(sys.argv[1])
    env, bus = keyed_scenario(out)
    obs = Observer()
    writer = can.Logger(str(out / "bus.log"))  # for the replay in the page, afterwards
    notifier = can.Notifier(bus, [obs, writer], timeout=0.05)
    monitor = subprocess.Popen([PY, "-m", "uwarm_hil.cli", "monitor", *BUS, "--stats-out",
                                str(out / "monitor.json"), "--timeout", "3"], env=env,
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    common = [*BUS, "--lockstep", "--no-realtime", "--run-dir", str(out)]
    ctrl = subprocess.Popen([PY, "-m", "controller.cli", *common, "--feedback-timeout", "1000"],
                            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    plant = subprocess.Popen([PY, "-m", "plant_emulator.cli", *common, "--watchdog-ms", "1000"],
                             env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    result: dict[str, Any] = {}
    t0 = time.monotonic()
    phases = result["phases_s"] = {}  # where the scenario's time goes (the test prints it)

    def mark(name: str) -> None:
        phases[name] = round(time.monotonic() - t0, 1)

    chromium, port = start_chromium(out / "chromium-profile")
    mark("chromium up")
    try:
        assert monitor.stdout is not None
        line = monitor.stdout.readline().strip()
        result["live_line"] = line
        mark("console up")
        wait(lambda: obs.monitor.state == "READY", "the controller in READY")
        mark("pair READY")
        asyncio.run(browse(port, line.removeprefix("live: "), out, obs, result))
        mark("live page done")
        click = result["click_at"]
        zero = next((t for t, t1, t2, on in obs.torques
                     if t > click and not on and t1 == 0.0 and t2 == 0.0), None)
        result["zero_torque_after_click_s"] = None if zero is None else zero - click
        result["torque_after_zero"] = [f for f in obs.torques if zero and f[0] > zero
                                       and (f[3] or f[1] or f[2])][:3]
        stop_processes(monitor, ctrl, plant)
        notifier.stop()
        writer.stop()
        replay = subprocess.Popen([PY, "-m", "uwarm_hil.cli", "monitor", "--replay",
                                   str(out / "bus.log"), "--speed", "2", "--no-realtime"],
                                  stdout=subprocess.PIPE, text=True)
        try:
            assert replay.stdout is not None
            result["replay_line"] = replay.stdout.readline().strip()
            mark("pair stopped, replay up")
            asyncio.run(browse_replay(port, result["replay_line"].split()[1], result))
            mark("replay page done")
        finally:
            stop_processes(replay)
    finally:
        stop_processes(monitor, ctrl, plant)
        notifier.stop()
        bus.shutdown()
        chromium.terminate()
        chromium.wait(timeout=30)
    result["monitor_rc"] = monitor.returncode
    result["monitor_stderr"] = monitor.stderr.read()[-500:] if monitor.stderr else ""
    result["monitor_stats"] = json.loads((out / "monitor.json").read_text())
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
