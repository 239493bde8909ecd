"""Every notebook as a student meets it: JupyterLab in Chromium, Run All, then look.

Not part of the plain ``pytest`` run (``tests/conftest.py`` skips ``tests/browser`` unless it is
named); ``.ci/run`` runs it after the unit tests with ``python -m pytest tests/browser``.

Set-up: the notebooks are copied into a temporary directory; JupyterLab serves that copy on
127.0.0.1 (random port, random token) with ``RERUN_NOTEBOOK_ASSET=serve-local`` (the viewer's
scripts from the installed package, offline), ``OMNILAB_TESTING=1`` (loops run
short) and ``OMNILAB_HEADLESS=0`` (sliders are real widgets, the viewer is inline), and with the
pre-save hook ``make lab`` uses. Debian's ``/usr/bin/chromium`` is driven by Playwright (no browser
download).

For each notebook: Run All; then no cell has an error output; the inline Rerun viewer is there
and its canvas draws (many distinct pixel colours, not one flat fill), and every view of the
blueprint the notebook showed has data in the viewer (the viewer is asked for its entities; the
views are those ``out/NN_name.views.json`` lists, as in the headless test); every slider of every
``interact`` goes to its maximum and its minimum and each move redraws the output (no
traceback); notebook 08's jog and e-stop panels say the base is closed after Run All, and once
the cells from Connect run again the jog drives the emulated base, E-STOP latches and reset
clears; no output shows a traceback; the browser console shows no error except the viewer's
offline update check (a failed request to a host other than this machine); saving the notebook
writes exactly the committed, stripped file. The server passes a tenth of Jupyter's iopub rate
(``IOPUB_MSG_RATE_LIMIT``), so a viewer fed in a burst fails on any machine.
Screenshots go to ``out/browser/NN_name_viewer.png``, ``NN_name_slider.png`` and, when a notebook
fails, ``NN_name_failed.png``. ``make browser-test`` runs the notebooks in two processes
(``-n 2``: a JupyterLab and a Chromium each), the slowest first; select one with
``-k 06_challenge``. Every wait is on a condition in the page (no fixed sleep but the 1.5 s that
show the latched e-stop does not drive); each notebook prints its phases and slowest cells.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import re
import secrets
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path
from urllib.parse import urlparse

import pytest

ROOT = Path(__file__).resolve().parents[2]
# The slowest first (seconds of one in ``make browser-test`` at load 6-8: 08 126, 05 113, 02 96,
# 04 90, 01 80, 03 72, 06 71, 07 39, 09 32), so that its two processes end about together.
SLOWEST_FIRST = ("08_hardware_in_the_loop", "05_idwa_spa", "02_vision", "04_apf", "01_calibration",
                 "03_dwa", "06_challenge", "07_recorded_runs", "09_tuning")
NOTEBOOKS = sorted((ROOT / "notebooks").glob("*.ipynb"),
                   key=lambda p: (SLOWEST_FIRST.index(p.stem) if p.stem in SLOWEST_FIRST else len(SLOWEST_FIRST), p.stem))
SHOTS = ROOT / "out" / "browser"
CHROMIUM = os.environ.get("OMNILAB_CHROMIUM", "/usr/bin/chromium")
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", "--no-first-run",
                 "--disable-default-apps", "--use-angle=swiftshader", "--enable-unsafe-swiftshader"]
RUN_LIMIT_S = float(os.environ.get("OMNILAB_BROWSER_RUN_LIMIT", 900))  # s, Run All of one shortened notebook (10-90 s here; CPU shared with the kernel)
VIEWER_LIMIT_S = 120  # s, until the viewer's canvas draws (software WebGL)
LOCAL_HOSTS = ("127.0.0.1", "localhost", "")
IOPUB_MSG_RATE_LIMIT = 100  # messages/s the test's server passes on iopub (Jupyter's default: 1000)
UPDATE_CHECK = "https://api.github.com/repos/rerun-io/rerun/releases"  # the viewer's "newer version?" fetch

playwright_sync = pytest.importorskip("playwright.sync_api", reason="pip install playwright (extra 'browser')")
if not Path(CHROMIUM).exists():
    pytest.skip(f"no Chromium at {CHROMIUM} (apt-get install -y chromium)", allow_module_level=True)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def lab(tmp_path_factory: pytest.TempPathFactory):
    work = tmp_path_factory.mktemp("lab")
    nbdir = work / "notebooks"
    shutil.copytree(ROOT / "notebooks", nbdir, ignore=shutil.ignore_patterns("out", ".ipynb_checkpoints"))
    cfg = work / "config"
    (cfg / "labconfig").mkdir(parents=True)
    # The "official Jupyter news?" toast would cover the notebook in the screenshots.
    (cfg / "labconfig" / "page_config.json").write_text(
        '{"disabledExtensions": {"@jupyterlab/apputils-extension:announcements": true}}')
    # Each cell's start and end in its metadata (the pre-save hook strips them): the test prints
    # the slowest cells of each notebook.
    (work / "settings" / "@jupyterlab" / "notebook-extension").mkdir(parents=True)
    (work / "settings" / "@jupyterlab" / "notebook-extension" / "tracker.jupyterlab-settings").write_text(
        '{"recordTiming": true}')
    port, token = _free_port(), secrets.token_hex(16)
    env = dict(os.environ, RERUN_NOTEBOOK_ASSET="serve-local", OMNILAB_TESTING="1", OMNILAB_HEADLESS="0",
               OMNILAB_STRIP_DIRS=str(nbdir), JUPYTER_CONFIG_DIR=str(cfg),
               JUPYTERLAB_SETTINGS_DIR=str(work / "settings"), JUPYTERLAB_WORKSPACES_DIR=str(work / "ws"),
               PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]).rstrip(os.pathsep))
    env.pop("MPLBACKEND", None)
    log = open(work / "lab.log", "w")
    cmd = [sys.executable, "-m", "jupyter", "lab", "--no-browser", "--ServerApp.ip=127.0.0.1",
           f"--ServerApp.port={port}", "--ServerApp.port_retries=0", f"--IdentityProvider.token={token}",
           f"--ServerApp.root_dir={nbdir}", "--LabApp.expose_app_in_browser=True",
           "--ContentsManager.pre_save_hook=omnilab.nbstrip.pre_save_hook",
           # A tenth of Jupyter's iopub rate limit (1000 messages/s over 3 s; the server drops what
           # is beyond): a notebook whose viewer gets its data in a burst of payloads fails here
           # on any machine, not only on a slow one where the burst outgrows the real limit.
           f"--ZMQChannelsWebsocketConnection.iopub_msg_rate_limit={IOPUB_MSG_RATE_LIMIT}",
           # Pings, but no closing of a kernel's websocket whose browser is slow to answer: on a
           # loaded machine Chromium, busy taking in the viewer's data, answered no ping for two
           # minutes, the server closed the socket, and the messages in flight (notebook 06's
           # last method) were lost.
           "--ServerApp.websocket_ping_timeout=0"]
    if hasattr(os, "geteuid") and os.geteuid() == 0:
        cmd.append("--allow-root")
    proc = subprocess.Popen(cmd, env=env, stdout=log, stderr=subprocess.STDOUT)
    try:
        deadline = time.monotonic() + 120
        while True:
            try:
                socket.create_connection(("127.0.0.1", port), 0.5).close()
                break
            except OSError:
                if proc.poll() is not None or time.monotonic() > deadline:
                    raise RuntimeError(f"JupyterLab did not start:\n{(work / 'lab.log').read_text()[-3000:]}") from None
                time.sleep(0.5)
        yield {"url": f"http://127.0.0.1:{port}", "token": token, "dir": nbdir, "log": work / "lab.log"}
    finally:
        proc.terminate()
        try:
            proc.wait(20)
        except subprocess.TimeoutExpired:
            proc.kill()
        log.close()


@pytest.fixture(scope="module")
def browser():
    with playwright_sync.sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        yield b
        b.close()


JS_CURRENT = "window.jupyterapp.shell.currentWidget"
JS_STATE = f"""() => {{ const nb = {JS_CURRENT}; const m = nb.content.model; let running = 0, done = 0;
    for (let i = 0; i < m.cells.length; i++) {{ const c = m.cells.get(i);
        if (c.type !== 'code') continue;
        if (c.executionState === 'running') running++;
        if (c.executionCount !== null) done++; }}
    return {{idle: nb.sessionContext.kernelDisplayStatus === 'idle', running, done}}; }}"""
JS_CELL_TIMES = f"""() => {{ const m = {JS_CURRENT}.content.model; const r = [];
    for (let i = 0; i < m.cells.length; i++) {{ const c = m.cells.get(i); const e = c.getMetadata('execution');
        if (c.type === 'code' && e && e['iopub.status.busy'] && e['iopub.status.idle'])
            r.push([i, (Date.parse(e['iopub.status.idle']) - Date.parse(e['iopub.status.busy'])) / 1000,
                    Date.parse(e['iopub.status.busy']) / 1000, Date.parse(e['iopub.status.idle']) / 1000,
                    Date.parse(e['iopub.execute_input']) / 1000, Date.parse(e['shell.execute_reply']) / 1000]); }}
    return r; }}"""
JS_ERRORS = f"""() => {{ const m = {JS_CURRENT}.content.model; const r = [];
    for (let i = 0; i < m.cells.length; i++) {{ const c = m.cells.get(i);
        if (c.type !== 'code') continue;
        for (const o of c.toJSON().outputs) if (o.output_type === 'error')
            r.push(`cell ${{i}}: ${{o.ename}}: ${{o.evalue}}`); }}
    return r; }}"""


def _distinct_colours(png: bytes, box: dict | None = None) -> tuple[int, float]:
    """(number of distinct RGB colours, share of pixels unlike the commonest colour), in ``box``
    (x, y, width, height in the picture's pixels) when given."""
    import numpy as np
    from PIL import Image

    a = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"))
    if box is not None:
        x0, y0 = max(0, int(box["x"])), max(0, int(box["y"]))
        a = a[y0:max(y0 + 1, int(box["y"] + box["height"])), x0:max(x0 + 1, int(box["x"] + box["width"]))]
    a = a.reshape(-1, 3)
    colours, counts = np.unique(a, axis=0, return_counts=True)
    return len(colours), 1.0 - counts.max() / counts.sum()


POLL_S = 0.1  # s between two looks at a condition in the page (every wait is on a condition)


def _wait_idle(page, timeout_s: float) -> None:
    page.wait_for_function(f"() => {JS_CURRENT}.sessionContext.kernelDisplayStatus === 'idle'",
                           timeout=timeout_s * 1000, polling=int(POLL_S * 1000))


# The page looks at its own conditions (``wait_for_function``, every POLL_S): a look from Python is
# a round trip through Playwright's driver and the browser process, and looking from Python every
# 0.1-0.2 s took a quarter of the test's CPU on a loaded machine (pytest, driver and browser
# process together), CPU the kernel and the viewer were waiting for.
JS_HELD = """([e, quiet_ms]) => { const html = e.innerHTML, now = performance.now();
    if (e.__omnilabHtml !== html) { e.__omnilabHtml = html; e.__omnilabSince = now; }
    return now - e.__omnilabSince >= quiet_ms; }"""


def _settled_html(output, page, quiet_s: float, limit_s: float = 60.0) -> str:
    """The SHA-1 of an output's HTML once it has held still for ``quiet_s`` (a redraw that was
    still arriving after Run All must not count as the slider's), at most ``limit_s``."""
    try:
        page.wait_for_function(JS_HELD, arg=[output.element_handle(), quiet_s * 1000],
                               timeout=limit_s * 1000, polling=int(POLL_S * 1000))
    except playwright_sync.TimeoutError:
        pass
    return hashlib.sha1(output.inner_html().encode()).hexdigest()


def _log_tail(path: Path) -> str:
    """The server log's last lines about kernels (a restart there explains a silent widget)."""
    text = path.read_text(errors="replace").splitlines() if path.exists() else []
    return " | ".join(line for line in text if "ernel" in line or "rror" in line)[-3000:] or "(nothing)"


def _wait_run_all(page, t0: float) -> None:
    """Until Run All is over: the kernel idle and no cell running or queued, five looks in a row
    0.2 s apart (a cell that raises stops the queue: the error check then names it)."""
    page.evaluate("globalThis.__omnilab_quiet = 0")
    try:
        page.wait_for_function(f"""() => {{ const s = ({JS_STATE})();
            globalThis.__omnilab_quiet = s.idle && s.running === 0 && s.done > 0 ? (globalThis.__omnilab_quiet || 0) + 1 : 0;
            return globalThis.__omnilab_quiet >= 5; }}""",
                               timeout=max(1.0, RUN_LIMIT_S - (time.monotonic() - t0)) * 1000, polling=200)
    except playwright_sync.TimeoutError:
        page.screenshot(path=str(SHOTS / "run_all_timeout.png"))
        pytest.fail(f"Run All still running after {RUN_LIMIT_S} s: {page.evaluate(JS_STATE)}")


# The viewer widget's script, patched as it loads so the test can ask each viewer what it holds
# (WebViewer.get_recording_schema): the entities that reached it, checked against the views of
# the blueprint the notebook showed (``out/NAME.views.json``, as headless).
VIEWER_NEW = "this.viewer = new WebViewer();"
VIEWER_PROBE = VIEWER_NEW + " (globalThis.__omnilab_viewers ??= []).push(this.viewer);"
JS_VIEWER_ENTITIES = """async () => { const out = [];
    for (const v of globalThis.__omnilab_viewers || []) {
        try { const s = await v.get_recording_schema({paths_only: true});
              out.push({recording: String(s.recording), entities: s.entities.map(e => e.entity_path)}); }
        catch (e) { out.push({error: String(e)}); } }
    return out; }"""


def _probe_viewer(route) -> None:
    if route.request.method != "GET":
        route.continue_()
        return
    response = route.fetch()
    text = response.text()
    assert VIEWER_NEW in text, "the viewer widget's script changed: update VIEWER_NEW (the test's probe)"
    route.fulfill(response=response, body=text.replace(VIEWER_NEW, VIEWER_PROBE))


def _viewer_problems(page, out_dir: Path, prefix: str) -> list[str]:
    """What the inline viewers lack: for each blueprint the notebook showed (its views saved in
    ``out_dir`` as ``prefix*.views.json``), the views with no entity in the viewer that shows that
    recording."""
    from omnilab.viz.views import empty_views, load_specs

    held = page.evaluate(JS_VIEWER_ENTITIES)
    problems = [f"viewer: {h['error']}" for h in held if "error" in h]
    for specs in sorted(out_dir.glob(f"{prefix}*.views.json")):
        name = specs.name.removesuffix(".views.json")
        mine = [h for h in held if "recording" in h and f"{name}-" in h["recording"]]
        if not mine:
            problems.append(f"{name}: no viewer holds its recording (viewers: {[h.get('recording') for h in held]})")
            continue
        entities = {"/" + e.strip("/") for e in mine[0]["entities"]}
        problems += [f"{name}: {p}" for p in empty_views(load_specs(specs), entities, every_series=False)]
    return problems


JS_VIEWER_TIMES = """() => (globalThis.__omnilab_viewers || []).map(v => { try {
        const r = v.get_active_recording_id(); const t = v.get_active_timeline(r); const range = v.get_time_range(r, t);
        return [t, v.get_current_time(r, t), range ? range.max : null]; }
    catch (e) { return String(e); } })"""


def _viewer_at_end(page, quiet_s: float = 1.0, limit_s: float = 20.0) -> None:
    """Until every viewer's time cursor stands at the end of its active timeline (if it has one)
    and neither has moved for ``quiet_s`` (the viewer took in all the data and follows its end:
    the picture is the notebook's last state), at most ``limit_s``."""
    try:
        page.wait_for_function(f"""quiet_ms => {{ const times = ({JS_VIEWER_TIMES})(), key = JSON.stringify(times, (k, v) => typeof v === 'bigint' ? String(v) : v), now = performance.now();
            if (globalThis.__omnilab_times !== key) {{ globalThis.__omnilab_times = key; globalThis.__omnilab_times_since = now; return false; }}
            return now - globalThis.__omnilab_times_since >= quiet_ms && times.length > 0
                && times.every(t => Array.isArray(t) && (t[2] === null || t[2] === undefined || String(t[1]) === String(t[2]))); }}""",
                               arg=quiet_s * 1000, timeout=limit_s * 1000, polling=200)
    except playwright_sync.TimeoutError:
        pass


def _uses_viewer(path: Path) -> bool:
    return "notebook_recording" in path.read_text() or "notebook_show" in path.read_text()


def test_notebooks_found() -> None:
    assert len(NOTEBOOKS) >= 6, NOTEBOOKS
    for name in ("01_calibration", "02_vision", "03_dwa", "04_apf", "05_idwa_spa", "06_challenge"):
        assert _uses_viewer(ROOT / "notebooks" / f"{name}.ipynb"), f"{name} shows no Rerun viewer"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_in_browser(path: Path, lab, browser) -> None:
    SHOTS.mkdir(parents=True, exist_ok=True)
    committed = (lab["dir"] / path.name).read_bytes()  # as copied from notebooks/ (stripped)
    page = browser.new_page(viewport={"width": 1400, "height": 1000})
    page.set_default_timeout(120_000)  # ms, one action on a page whose renderer shares a loaded CPU
    errors: list[str] = []
    failed_remote: list[str] = []
    page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
    page.on("pageerror", lambda e: errors.append(f"page error: {e}"))

    def on_failed(request) -> None:
        if urlparse(request.url).hostname not in LOCAL_HOSTS:
            failed_remote.append(request.url)

    page.on("requestfailed", on_failed)
    page.route("**/widget.js", _probe_viewer)
    # The viewer's shader translator logs some 10 000 debug lines per notebook to the console;
    # each one crossed to Playwright's driver and to pytest (the console listener above) and
    # cost the three of them more CPU than the kernel's cells. Only errors are checked.
    page.add_init_script("console.debug = () => {};")
    phases: dict[str, float] = {}
    mark = [time.monotonic()]

    def phase(name: str) -> None:
        now = time.monotonic()
        phases[name] = phases.get(name, 0.0) + now - mark[0]
        mark[0] = now

    try:
        # A workspace of its own, reset: no tab of an earlier notebook (and its viewer) comes back.
        page.goto(f"{lab['url']}/lab/workspaces/{path.stem}/tree/{path.name}?reset&token={lab['token']}")
        page.wait_for_function(f"() => window.jupyterapp && {JS_CURRENT} && {JS_CURRENT}.sessionContext",
                               timeout=120_000, polling=int(POLL_S * 1000))
        phase("lab page")
        page.wait_for_function(f"() => {JS_CURRENT}.sessionContext.session && {JS_CURRENT}.sessionContext.session.kernel",
                               timeout=120_000, polling=int(POLL_S * 1000))
        _wait_idle(page, 120)
        phase("kernel start")
        t0 = time.monotonic()
        page.evaluate("window.jupyterapp.commands.execute('notebook:run-all-cells')")
        _wait_run_all(page, t0)
        run_s = time.monotonic() - t0
        phase("run all")
        cells = page.evaluate(JS_CELL_TIMES)
        slowest = sorted(cells, key=lambda c: -c[1])[:4]
        if os.environ.get("OMNILAB_BROWSER_DEBUG"):
            wall0 = time.time() - (time.monotonic() - t0)
            print(path.name, "cells (index, s, busy, idle, input, reply) from Run All:",
                  [(c[0], round(c[1], 1), *(round(x - wall0, 1) for x in c[2:])) for c in cells])
        cell_errors = page.evaluate(JS_ERRORS)
        assert cell_errors == [], f"{path.name}: error outputs after Run All: {cell_errors}"

        if _uses_viewer(path):
            canvas = page.locator(".jp-OutputArea-output canvas").first
            canvas.wait_for(state="attached", timeout=VIEWER_LIMIT_S * 1000)
            canvas.evaluate("e => e.scrollIntoView({block: 'center'})")  # (a loading canvas never holds still)
            # Every view of the blueprint gets its data (asked of the viewer, once a second: a
            # screenshot while the viewer takes in its data waits for software WebGL to draw
            # and costs seconds of CPU, so the canvas is looked at once the data is in).
            deadline = time.monotonic() + VIEWER_LIMIT_S
            while (missing := _viewer_problems(page, lab["dir"] / "out", path.stem[:3])) and time.monotonic() < deadline:
                time.sleep(1.0)
            phase("viewer data")
            _viewer_at_end(page)  # the viewer settled on the notebook's last state for the picture
            deadline, seen = time.monotonic() + VIEWER_LIMIT_S, (0, 0.0)
            while True:  # the canvas draws: the page's screenshot, cut to the canvas's box
                box = canvas.bounding_box()
                shot = page.screenshot(path=str(SHOTS / f"{path.stem}_viewer.png"))
                seen = _distinct_colours(shot, box) if box else (0, 0.0)
                if (seen[0] >= 200 and seen[1] >= 0.05) or time.monotonic() > deadline:
                    break
                time.sleep(1.0)
            phase("viewer shot")
            assert seen[0] >= 200 and seen[1] >= 0.05, (
                f"{path.name}: the Rerun viewer's canvas does not draw ({seen[0]} colours, "
                f"{100 * seen[1]:.1f} % off the background)")
            assert missing == [], f"{path.name}: views of the inline viewer without data: {missing}"

        interacts = page.locator(".widget-interact")
        assert interacts.count() or "interact(" not in path.read_text(), f"{path.name}: interact() drew no widget"
        for i in range(interacts.count()):
            _drive_interact(page, interacts.nth(i), f"{path.name} interact {i}", lab["log"])
        phase("sliders")
        if interacts.count():
            interacts.first.scroll_into_view_if_needed()
            page.screenshot(path=str(SHOTS / f"{path.stem}_slider.png"))
        phase("slider shot")
        if "jog_panel(" in path.read_text():
            _drive_base_panels(page, path)
        phase("base panels")
        assert not _tracebacks(page), f"{path.name}: an output shows a traceback: {_tracebacks(page)[:1500]}"

        # Saving from Lab writes the stored form (the pre-save hook): git would see no change.
        before = (lab["dir"] / path.name).stat().st_mtime_ns
        page.evaluate("async () => { await window.jupyterapp.commands.execute('docmanager:save'); }")
        deadline = time.monotonic() + 30
        while (lab["dir"] / path.name).stat().st_mtime_ns == before and time.monotonic() < deadline:
            time.sleep(POLL_S)
        assert (lab["dir"] / path.name).stat().st_mtime_ns != before, f"{path.name}: saving from Lab wrote nothing"
        saved = (lab["dir"] / path.name).read_bytes()
        phase("save")
        assert saved == committed, f"{path.name}: saving from Lab changed the file (outputs kept?)"

        unexpected = [e for e in errors if not _update_check(e, failed_remote)]
        assert unexpected == [], f"{path.name}: console errors: {unexpected[:5]}"
        print(f"{path.name}: Run All {run_s:.0f} s (slowest cells: "
              + ", ".join(f"{c[0]} {c[1]:.0f} s" for c in slowest) + "); phases (s): "
              + ", ".join(f"{k} {v:.0f}" for k, v in phases.items()) + f"; load {os.getloadavg()}")
        print(f"{path.name}: remote requests that failed (offline): {failed_remote}")
    except BaseException:
        try:  # what the page showed (best effort: a page that hangs must not hide the failure)
            page.screenshot(path=str(SHOTS / f"{path.stem}_failed.png"), timeout=60_000)
        except Exception as e:
            print(f"{path.name}: no screenshot of the failure: {e}")
        raise
    finally:
        try:
            page.evaluate(f"{JS_CURRENT}.sessionContext.shutdown()")
        except Exception:
            pass
        page.close()


SETTLE_S = 0.5  # s an output must hold still, with the kernel idle, to count as redrawn
REDRAW_LIMIT_S = 120  # s from a slider's move to its redraw (the kernel shares the CPU)


def _tracebacks(page) -> str:
    """The text of every output in the notebook that shows a traceback ('' when none does)."""
    return page.evaluate(f"""() => Array.from({JS_CURRENT}.node.querySelectorAll('.jp-OutputArea-output'))
        .map(e => e.innerText).filter(t => t.includes('Traceback')).join('\\n---\\n')""")


JS_MARK_OLD = "e => e.querySelectorAll('.jp-OutputArea-child').forEach(c => c.dataset.omnilabOld = '1')"
JS_REDRAWN = """e => { const c = Array.from(e.querySelectorAll('.jp-OutputArea-child'));
    return c.length > 0 && c.some(x => !x.dataset.omnilabOld); }"""


def _await_redraw(page, output, what: str, log: Path) -> None:
    """Until ``output`` holds a newly drawn child (the ones before the move were marked with
    JS_MARK_OLD: a redraw that looks the same still counts) and has held still for SETTLE_S with
    the kernel idle."""
    try:
        page.wait_for_function(JS_REDRAWN, arg=output.element_handle(), timeout=REDRAW_LIMIT_S * 1000,
                               polling=int(POLL_S * 1000))
    except playwright_sync.TimeoutError:
        pytest.fail(f"{what}: no redraw {REDRAW_LIMIT_S} s after the move; kernel {page.evaluate(JS_STATE)}; "
                    f"output {output.inner_text()[:300]!r}; server log: {_log_tail(log)}")
    _wait_idle(page, REDRAW_LIMIT_S)
    _settled_html(output, page, quiet_s=SETTLE_S)
    _wait_idle(page, REDRAW_LIMIT_S)


def _drive_interact(page, box, what: str, log: Path) -> None:
    """Every slider of an ``interact`` to its maximum and to its minimum (End, Home on the focused
    handle): each move redraws the output below and shows no traceback. A slider whose handle
    says (aria-valuenow) it is at that end already gets the key too, and a moment to show it
    does not move."""
    box.scroll_into_view_if_needed()
    output = box.locator(".widget-output").first
    _settled_html(output, page, quiet_s=SETTLE_S)  # a redraw still arriving after Run All must not count
    sliders = box.locator(".widget-slider")
    assert sliders.count(), f"{what}: no slider"
    for k in range(sliders.count()):
        slider = sliders.nth(k)
        label = slider.locator(".widget-label").first.inner_text() or f"slider {k}"
        readout, handle = slider.locator(".widget-readout").first, slider.locator(".noUi-handle").first
        moved = 0
        for key, end in (("End", "aria-valuemax"), ("Home", "aria-valuemin")):
            value = readout.inner_text()
            at_end = handle.get_attribute("aria-valuenow") == handle.get_attribute(end)
            output.evaluate(JS_MARK_OLD)
            handle.focus()
            handle.press(key)
            deadline = time.monotonic() + (0.3 if at_end else 10.0)
            while readout.inner_text() == value and time.monotonic() < deadline:
                page.wait_for_timeout(POLL_S * 1000)
            if readout.inner_text() == value:
                continue  # it started at this end
            moved += 1
            _await_redraw(page, output, f"{what}, {label} to {readout.inner_text()}", log)
            assert "Traceback" not in output.inner_text(), (
                f"{what}, {label} at {readout.inner_text()}: {output.inner_text()[:1500]}")
        assert moved, f"{what}: {label} moved to neither end"


def _cell_index(path: Path, needle: str) -> int:
    cells = json.loads(path.read_text())["cells"]
    return next(i for i, c in enumerate(cells) if c["cell_type"] == "code" and needle in "".join(c["source"]))


def _run_cells(page, indices: list[int]) -> None:
    """Run these cells one after the other (each command returns once its cell has run)."""
    for i in indices:
        page.evaluate(f"async () => {{ const nb = {JS_CURRENT}; nb.content.activeCellIndex = {i};"
                      " await window.jupyterapp.commands.execute('notebook:run-cell'); }")
    _wait_idle(page, RUN_LIMIT_S)


def _wait_text(page, locator, wanted: str, what: str, limit_s: float = 60) -> None:
    """Until ``locator``'s text matches the regular expression ``wanted`` (its DOM text: a cell
    scrolled out of view renders none)."""
    deadline = time.monotonic() + limit_s
    while not re.search(wanted, text := " ".join(locator.all_text_contents())):
        if time.monotonic() > deadline:
            pytest.fail(f"{what}: {wanted!r} not shown within {limit_s} s; it says {text[:400]!r}")
        page.wait_for_timeout(POLL_S * 1000)


def _drive_base_panels(page, path: Path) -> None:
    """Notebook 08's jog and e-stop panels. After Run All the base is closed: every slider and
    button says so. Then the cells from Connect to the e-stop panel run again: the jog slider
    drives the emulated base (the status line says DRIVE, the encoders report the speed),
    release stops it, E-STOP latches (beside the button and in the status line), reset clears."""
    def panel(needle: str):
        return page.locator(".jp-Cell").nth(_cell_index(path, needle)).locator(".jp-OutputArea")

    jog, estop = panel("jog_panel("), panel("estop_panel(")
    for area, name in ((jog, "jog"), (estop, "e-stop")):
        area.scroll_into_view_if_needed()
        for k in range(area.locator(".noUi-handle").count()):
            area.locator(".noUi-handle").nth(k).focus()
            area.locator(".noUi-handle").nth(k).press("End")
            _wait_text(page, area, "the base is closed", f"{path.name}: {name} slider {k} on the closed base")
        for k in range(area.locator("button").count()):
            area.locator("button").nth(k).click()
            _wait_text(page, area, "the base is closed", f"{path.name}: {name} button {k} on the closed base")
    connect = _cell_index(path, "emulated_robot(")
    _run_cells(page, [connect, _cell_index(path, "StatusLine("), _cell_index(path, "jog_panel("),
                      _cell_index(path, "estop_panel(")])
    status, jog, estop = panel("StatusLine(").locator(".widget-html"), panel("jog_panel("), panel("estop_panel(")
    _wait_text(page, estop, "e-stop released", f"{path.name}: the e-stop panel of the reopened base")
    vx = jog.locator(".widget-slider").first
    vx.locator(".noUi-handle").first.focus()
    vx.locator(".noUi-handle").first.press("End")  # vx to +0.3 m/s: the dead-man drives for 1 s
    _wait_text(page, status, r"DRIVE .*v \(\+0\.[1-3]", f"{path.name}: the status line after jogging vx")
    jog.get_by_role("button", name="release", exact=True).click()
    _wait_text(page, status, r"v \(\+0\.00, \+0\.00\)", f"{path.name}: the status line after release")
    estop.get_by_role("button", name="E-STOP", exact=True).click()
    _wait_text(page, estop, "E-STOP LATCHED", f"{path.name}: the e-stop panel after E-STOP")
    _wait_text(page, status, "E-STOP", f"{path.name}: the status line after E-STOP")
    jog.locator("button", has_text="drive").click()  # ignored while latched
    page.wait_for_timeout(1500)
    assert not re.search(r"DRIVE|v \(\+0\.[1-3]", " ".join(status.all_text_contents())), (
        f"{path.name}: the base drove with the e-stop latched: {status.all_text_contents()}")
    estop.get_by_role("button", name="reset e-stop", exact=True).click()
    _wait_text(page, estop, "e-stop released", f"{path.name}: the e-stop panel after reset")
    _run_cells(page, [_cell_index(path, "robot.close()")])
    _wait_text(page, estop, "the base is closed", f"{path.name}: the e-stop panel after closing again")


def _update_check(message: str, failed_remote: list[str]) -> bool:
    """The viewer asks GitHub for its latest release; offline that fetch fails. Nothing else may
    fail, and these two messages only while that request (and no other remote one) did fail."""
    if not failed_remote or not all(u.startswith(UPDATE_CHECK) for u in failed_remote):
        return False
    return (message.startswith("Failed to load resource: net::ERR_")
            or (message.startswith("TypeError: Failed to fetch") and "ehttp" in message))
