"""Starting, driving and stopping the Rerun viewer binary: `dualtele view`, the screenshot
script and the viewer tests all go through here.

The `rerun` on PATH is a Python wrapper that runs the viewer binary as a child process; ending
the wrapper leaves the viewer running. So the binary is started directly, in a process group
of its own, and stopped by ending that group. It listens on 127.0.0.1 only.

Once the viewer has loaded a run's recordings (their blueprint sets the layout), `show_run`
fits the y ranges of the views to the run's time series (`blueprint.fitted_ranges`) through
the viewer's control API: the recorded blueprint cannot know them, the data arriving after it.

Headless: `rerun --headless --renderer vulkan` paints off-screen with a Vulkan device. On a
machine without a GPU that is Mesa's software rasteriser lavapipe (Debian package
`mesa-vulkan-drivers`); the viewer's GL backend does not work on llvmpipe. The headless viewer
gets a throw-away HOME so that it neither reads nor writes a user's settings.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import tempfile
import time
from pathlib import Path

from dualtele.transport.ports import free_base_port
from dualtele.viz.blueprint import fitted_ranges

LAVAPIPE_ICDS = ("/usr/share/vulkan/icd.d/lvp_icd.x86_64.json", "/usr/share/vulkan/icd.d/lvp_icd.aarch64.json",
                 "/usr/share/vulkan/icd.d/lvp_icd.json")
INSTALL_HINT = "apt-get install mesa-vulkan-drivers (Mesa's software Vulkan driver, lavapipe)"
HOST = "127.0.0.1"


class ViewerError(RuntimeError):
    """The viewer could not be started or did not answer; the message says why."""


def viewer_binary() -> Path:
    """The viewer binary of the installed rerun-sdk (not the Python wrapper on PATH)."""
    env = os.environ.get("RERUN_CLI_PATH")
    if env:
        return Path(env)
    try:
        import rerun_cli
    except ImportError as e:
        raise ViewerError("rerun-sdk is not installed (no rerun_cli package)") from e
    exe = Path(rerun_cli.__file__).parent / ("rerun.exe" if os.name == "nt" else "rerun")
    if not exe.exists():
        raise ViewerError(f"the Rerun viewer binary is missing: {exe}")
    return exe


def lavapipe_icd() -> Path | None:
    """Mesa's software Vulkan driver manifest, if installed."""
    return next((Path(p) for p in LAVAPIPE_ICDS if Path(p).exists()), None)


def viewer_command(files, *, port: int, web: bool = False, web_port: int | None = None,
                   headless: bool = False, size: tuple[int, int] | None = None) -> list[str]:
    cmd = [str(viewer_binary()), "--bind", HOST, "--port", str(port)]
    if web:
        cmd += ["--web-viewer", "--web-viewer-port", str(web_port or 9090)]
    if headless:
        cmd += ["--headless", "--renderer", "vulkan"]
    if size:
        cmd += ["--window-size", f"{size[0]}x{size[1]}"]
    return cmd + [str(Path(f).resolve()) for f in files]


def stop_group(proc: subprocess.Popen, timeout: float = 10.0) -> None:
    """End a process started with start_new_session=True and everything in its group."""
    for sig in (signal.SIGTERM, signal.SIGKILL):
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            break
        try:
            proc.wait(timeout=timeout)
            break
        except subprocess.TimeoutExpired:
            continue
    try:                   # a child may outlive the group leader for a moment
        os.killpg(proc.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass


class ViewerProcess:
    """The viewer binary in a process group of its own; `client()` drives it (rerun.Viewer)."""

    def __init__(self, cmd: list[str], port: int, env: dict | None = None, quiet: bool = False,
                 home: tempfile.TemporaryDirectory | None = None):
        self.port = port
        self._home = home
        self.log_path = Path(home.name) / "viewer.log" if home is not None else None
        out = open(self.log_path, "wb") if self.log_path else (subprocess.DEVNULL if quiet else None)
        self.proc = subprocess.Popen(cmd, env=env, stdin=subprocess.DEVNULL, stdout=out,
                                     stderr=subprocess.STDOUT if out is not None else None, start_new_session=True)
        if self.log_path:
            out.close()

    def client(self, timeout: float = 60.0):
        """Connect to the viewer's control API once it listens."""
        import rerun as rr
        end = time.monotonic() + timeout
        err = None
        while time.monotonic() < end:
            if self.proc.poll() is not None:
                raise ViewerError(f"the viewer exited ({self.proc.returncode}) {self.log_tail()}".strip())
            try:
                v = rr.Viewer.connect(f"rerun+http://{HOST}:{self.port}/proxy")
                v.get_state()
                return v
            except Exception as e:           # not listening yet
                err = e
                time.sleep(0.3)
        raise ViewerError(f"the viewer did not answer within {timeout:.0f} s: {err}")

    def log_tail(self, n: int = 2000) -> str:
        try:
            return self.log_path.read_text(errors="replace")[-n:]
        except (OSError, AttributeError):
            return ""

    def wait(self) -> int:
        """Wait for the viewer to be closed; Ctrl-C, SIGTERM or a hang-up end its whole group."""
        old = {s: signal.getsignal(s) for s in (signal.SIGTERM, signal.SIGHUP)}

        def interrupt(signum, frame):
            raise KeyboardInterrupt
        for s in old:
            signal.signal(s, interrupt)
        try:
            return self.proc.wait()
        except KeyboardInterrupt:
            return 130
        finally:
            self.stop()
            for s, h in old.items():
                signal.signal(s, h)

    def stop(self) -> None:
        if self.proc is not None:
            stop_group(self.proc)
        if self._home is not None:
            shutil.rmtree(self._home.name, ignore_errors=True)
            self._home = None

    def __enter__(self) -> ViewerProcess:
        return self

    def __exit__(self, *exc) -> None:
        self.stop()


def start_headless(files=(), size: tuple[int, int] = (1600, 1000), port: int | None = None) -> ViewerProcess:
    """A headless viewer (software Vulkan, throw-away HOME) with `files` opened in that order."""
    icd = lavapipe_icd()
    if icd is None and not os.environ.get("VK_ICD_FILENAMES"):
        raise ViewerError(f"no software Vulkan driver for the headless viewer: {INSTALL_HINT}")
    port = port or free_base_port(1)
    home = tempfile.TemporaryDirectory(prefix="dualtele-viewer-home-")
    h = Path(home.name)
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    env.update(HOME=str(h), XDG_CONFIG_HOME=str(h / ".config"), XDG_DATA_HOME=str(h / ".local"),
               XDG_CACHE_HOME=str(h / ".cache"), RUST_LOG=env.get("RUST_LOG", "warn"))
    if icd is not None and not os.environ.get("VK_ICD_FILENAMES"):
        env["VK_ICD_FILENAMES"] = str(icd)
    return ViewerProcess(viewer_command(files, port=port, headless=True, size=size), port, env, home=home)


# ------------------------------------------------------------------ driving a viewer
def _state_key(st) -> tuple:
    recs = tuple(sorted((r.store_id, r.current_timeline,
                         tuple((t.name, t.start, t.end) for t in r.timelines)) for r in st.recordings))
    views = tuple(sorted((str(v.view_id), v.name, len(v.reports)) for v in st.views))
    return recs, views, tuple(s.name for s in st.loading)


def settle(client, timeout: float = 90.0, quiet_for: float = 1.5, views: int = 1):
    """Poll the viewer until nothing loads, it shows at least `views` views and its state has
    not changed for `quiet_for` seconds; return that state (rerun's ViewerState)."""
    t0 = time.monotonic()
    last, since = None, t0
    while time.monotonic() - t0 < timeout:
        st = client.get_state()
        key = _state_key(st)
        now = time.monotonic()
        if key != last:
            last, since = key, now
        elif not st.loading and st.recordings and len(st.views) >= views and now - since >= quiet_for:
            return st
        time.sleep(0.25)
    raise ViewerError(f"the viewer was still loading after {timeout:.0f} s")


def _scheme_of(run_dir: Path) -> str:
    """The scheme a run folder's config names ("paper" where it says none or cannot be read)."""
    import yaml
    try:
        scheme = (yaml.safe_load((Path(run_dir) / "config.yaml").read_text()) or {}).get("scheme", "paper")
        from dualtele.schemes import registry
        return registry.resolve(scheme)
    except Exception:
        return "paper"


def show_run(client, run_dir: Path, timeout: float = 90.0):
    """Wait until the run's recordings are shown with their blueprint, then fit the views' y
    ranges to the run's time series. Returns (state, {view name: range applied})."""
    st = settle(client, timeout, views=2)
    ranges = fitted_ranges(run_dir, _scheme_of(run_dir))
    by_name = {v.name: v.view_id for v in st.views}
    patch = {f"/view/{by_name[n]}/ScalarAxis": {"ScalarAxis": {"range": list(r)}}
             for n, r in ranges.items() if n in by_name}
    if patch:
        client.set_blueprint(patch, of="recording", mode="partial")
        st = settle(client, timeout, quiet_for=0.5, views=2)
    return st, {n: r for n, r in ranges.items() if n in by_name}


def end_of_run(client, st) -> None:
    """Stop the time cursor at the end of the experiment time `t` (the viewer plays on opening)."""
    rec = next(r for r in st.recordings if r.store_id == st.active_recording)
    t = next(t for t in rec.timelines if t.name == "t")
    client.set_time(timeline="t", duration=t.end * 1e-9, play_state="paused")


def screenshot_run(run_dir: Path, files, out: Path, size: tuple[int, int] = (1600, 1000)):
    """Open `files` (in that order) in a headless viewer as `dualtele view` shows them, paused at
    the end of the run, and save a screenshot to `out`. Returns (state, seconds per step)."""
    t0 = time.monotonic()
    with start_headless(files, size=size) as vp:
        client = vp.client()
        t1 = time.monotonic()
        st, _ = show_run(client, run_dir)
        end_of_run(client, st)
        t2 = time.monotonic()
        out = Path(out).resolve()
        out.parent.mkdir(parents=True, exist_ok=True)
        client.save_screenshot(str(out))
        st = client.get_state()
        return st, {"start": t1 - t0, "load": t2 - t1, "shot": time.monotonic() - t2}
