"""Tests of planner.viz: static HTML export (rendered in headless Chromium) and live server.

Chromium is driven through the DevTools protocol over ``--remote-debugging-pipe``
(stdlib only, no port, no selenium). Tests that need it are skipped when no
Chromium binary is installed (Debian: ``apt-get install -y chromium``).
"""

from __future__ import annotations

import base64
import io
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytest.importorskip("meshcat")
from planner.viz import Scene, hector_urdf_path  # noqa: E402

OBSTACLE = 0xCC3333
DURATION = 2.0  # [s]
TARGET = (0.0, 0.0, 0.4)  # camera target [m]
CHROMIUM = next((p for p in map(shutil.which, ("chromium", "chromium-browser",
                                                "google-chrome", "chrome")) if p), None)
needs_chromium = pytest.mark.skipif(
    CHROMIUM is None, reason="Chromium not installed (apt-get install -y chromium)")


# ------------------------------------------------------------------ scene data
def rot_z(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def pose(p, yaw: float) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = rot_z(yaw), p
    return T


def trajectory(n: int = 41) -> tuple[np.ndarray, np.ndarray]:
    """A 2 s straight-line motion with a yaw rotation: (times [s], (n,4,4) poses)."""
    t = np.linspace(0.0, DURATION, n)
    Ts = np.array([pose((-1.5 + 1.5 * ti, -1.0 + ti, 0.3 + 0.2 * ti), 0.8 * ti) for ti in t])
    return t, Ts


def build_box_scene() -> Scene:
    scene = Scene(title="SE(3) two spheres")
    scene.add_body_box("body", size=(0.4, 0.3, 0.1), color=0x3366CC)
    scene.add_body_axes("body", scale=0.3)
    scene.add_sphere("obstacles/0", center=(0.3, -0.9, 0.4), radius=0.45, color=OBSTACLE)
    scene.add_sphere("obstacles/1", center=(1.3, 0.2, 0.5), radius=0.3, color=OBSTACLE,
                     opacity=0.35)
    t, Ts = trajectory()
    for k in range(3):
        scene.add_frame(f"waypoints/{k}", Ts[20 * k])
    scene.add_line("path", Ts[:, :3, 3])
    scene.set_animation("body", t, Ts, fps=30)
    scene.set_camera(eye=(1.5, -3.5, 2.5), target=TARGET)
    return scene


# ------------------------------------------------------ minimal DevTools client
class Chromium:
    """Headless Chromium controlled over the DevTools pipe (fds 3/4 in the child)."""

    def __init__(self, width: int = 800, height: int = 600) -> None:
        self.profile = tempfile.mkdtemp(prefix="planner-viz-chromium-")
        import fcntl

        cmd_r, self._cmd_w = os.pipe()
        self._out_r, out_w = os.pipe()
        # fds >= 10 so that they cannot collide with 3/4 in the child.
        hi_r, hi_w = (fcntl.fcntl(fd, fcntl.F_DUPFD_CLOEXEC, 10) for fd in (cmd_r, out_w))
        os.close(cmd_r), os.close(out_w)
        args = ["--headless", "--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader",
                "--disable-quic", "--no-first-run", "--disable-background-networking",
                "--disable-component-update", "--disable-sync", "--disable-extensions",
                "--mute-audio", f"--user-data-dir={self.profile}",
                f"--window-size={width},{height}", "--remote-debugging-pipe", "about:blank"]
        # Chromium reads DevTools commands from fd 3 and answers on fd 4.
        shim = ("import os, sys; os.dup2(int(sys.argv[1]), 3); os.dup2(int(sys.argv[2]), 4); "
                "os.close(int(sys.argv[1])); os.close(int(sys.argv[2])); "
                "os.execv(sys.argv[3], sys.argv[3:])")
        self.proc = subprocess.Popen(
            [sys.executable, "-c", shim, str(hi_r), str(hi_w), CHROMIUM, *args],
            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
            pass_fds=(hi_r, hi_w), start_new_session=True)
        os.close(hi_r), os.close(hi_w)
        self._buf = b""
        self._id = 0
        self.events: list[dict[str, Any]] = []
        try:
            self._attach(width, height)
        except Exception:
            self.close()
            raise

    def _attach(self, width: int, height: int) -> None:
        target = self.call("Target.createTarget", url="about:blank")["targetId"]
        self.session = self.call("Target.attachToTarget", targetId=target,
                                 flatten=True)["sessionId"]
        for domain in ("Page", "Runtime", "Network", "Log"):
            self.call(f"{domain}.enable", session=True)
        self.call("Emulation.setDeviceMetricsOverride", session=True, width=width,
                  height=height, deviceScaleFactor=1, mobile=False)

    def _read_message(self, deadline: float) -> dict[str, Any]:
        import select

        while b"\0" not in self._buf:
            left = deadline - time.monotonic()
            if left <= 0 or not select.select([self._out_r], [], [], left)[0]:
                raise TimeoutError("no answer from Chromium")
            chunk = os.read(self._out_r, 1 << 20)
            if not chunk:
                raise RuntimeError("Chromium closed the DevTools pipe")
            self._buf += chunk
        raw, self._buf = self._buf.split(b"\0", 1)
        return json.loads(raw)

    def call(self, method: str, session: bool = False, timeout: float = 60.0,
             **params: Any) -> dict[str, Any]:
        """Send one DevTools command and return its result (events are kept)."""
        self._id += 1
        msg: dict[str, Any] = {"id": self._id, "method": method, "params": params}
        if session:
            msg["sessionId"] = self.session
        os.write(self._cmd_w, json.dumps(msg).encode() + b"\0")
        deadline = time.monotonic() + timeout
        while True:
            reply = self._read_message(deadline)
            if reply.get("id") == self._id:
                if "error" in reply:
                    raise RuntimeError(f"{method}: {reply['error']}")
                return reply.get("result", {})
            self.events.append(reply)

    def wait_event(self, method: str, timeout: float = 60.0) -> dict[str, Any]:
        deadline = time.monotonic() + timeout
        for e in self.events:
            if e.get("method") == method:
                return e
        while True:
            e = self._read_message(deadline)
            self.events.append(e)
            if e.get("method") == method:
                return e

    def evaluate(self, expression: str, await_promise: bool = False) -> Any:
        result = self.call("Runtime.evaluate", session=True, expression=expression,
                           returnByValue=True, awaitPromise=await_promise)
        if "exceptionDetails" in result:
            raise RuntimeError(f"JS error in {expression!r}: {result['exceptionDetails']}")
        return result["result"].get("value")

    def open(self, url: str) -> None:
        self.call("Page.navigate", session=True, url=url)
        self.wait_event("Page.loadEventFired")

    def wait_for(self, expression: str, timeout: float = 45.0) -> Any:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            value = self.evaluate(expression)
            if value:
                return value
            time.sleep(0.1)
        raise TimeoutError(expression)

    def screenshot(self):
        from PIL import Image

        # Let the viewer render two frames after any scene change.
        self.evaluate("new Promise(r => { viewer.set_dirty(); requestAnimationFrame("
                      "() => requestAnimationFrame(r)); })", await_promise=True)
        data = self.call("Page.captureScreenshot", session=True, format="png")["data"]
        return Image.open(io.BytesIO(base64.b64decode(data))).convert("RGB")

    def errors(self) -> list[str]:
        out = []
        for e in self.events:
            m, p = e.get("method"), e.get("params", {})
            if m == "Runtime.exceptionThrown":
                out.append(json.dumps(p.get("exceptionDetails", {}))[:500])
            elif m == "Runtime.consoleAPICalled" and p.get("type") == "error":
                out.append(json.dumps(p.get("args", []))[:500])
        return out

    def requested_urls(self) -> list[str]:
        return [e["params"]["request"]["url"] for e in self.events
                if e.get("method") == "Network.requestWillBeSent"]

    def close(self) -> None:
        """Close the browser, then kill what is left of its own process group."""
        import signal

        if self.proc.poll() is None:
            try:
                self.call("Browser.close", timeout=3)
            except Exception:
                pass
            try:
                self.proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                pass
        try:
            os.killpg(self.proc.pid, signal.SIGKILL)  # our session: pgid == pid
        except ProcessLookupError:
            pass
        self.proc.wait(timeout=10)
        os.close(self._cmd_w), os.close(self._out_r)
        shutil.rmtree(self.profile, ignore_errors=True)


@pytest.fixture
def chromium():
    if CHROMIUM is None:
        pytest.skip("Chromium not installed (apt-get install -y chromium)")
    browser = Chromium()
    yield browser
    browser.close()


# --------------------------------------------------------------- image checks
def colour_stats(img) -> tuple[int, int]:
    """(number of distinct colours, number of obstacle-red pixels)."""
    a = np.asarray(img).astype(int)
    distinct = len(np.unique(a.reshape(-1, 3) @ np.array([1 << 16, 1 << 8, 1])))
    r, g, b = a[..., 0], a[..., 1], a[..., 2]
    red = int(np.count_nonzero((r > 120) & (r > 2 * g) & (r > 2 * b)))
    return distinct, red


def check_camera(chromium: Chromium, eye, target) -> None:
    """The camera is at ``eye`` and looks at ``target`` (meshcat world frame [m])."""
    cam = chromium.evaluate("""(() => {
      const V = viewer.camera.position.constructor, p = new V(), d = new V();
      viewer.camera.getWorldPosition(p); viewer.camera.getWorldDirection(d);
      return {p: p.toArray(), d: d.toArray()};
    })()""")
    to_meshcat = lambda v: np.array([v[0], -v[2], v[1]])  # three.js y-up -> z-up
    np.testing.assert_allclose(to_meshcat(cam["p"]), eye, atol=1e-6)
    expected = np.subtract(target, eye) / np.linalg.norm(np.subtract(target, eye))
    np.testing.assert_allclose(to_meshcat(cam["d"]), expected, atol=1e-6)


SEEK_AND_READ = """(() => {{
  viewer.animator.pause(); viewer.animator.seek({t});
  const o = viewer.scene_tree.find(["meshcat", "body"]).object;
  return {{p: o.position.toArray(), q: o.quaternion.toArray()}};
}})()"""


# ---------------------------------------------------------------------- tests
def test_import_planner_does_not_import_meshcat():
    code = "import sys, planner; assert 'meshcat' not in sys.modules, 'meshcat imported'"
    root = Path(__file__).resolve().parents[1]
    subprocess.run([sys.executable, "-c", code], check=True, cwd=root, timeout=60)


def test_html_is_self_contained_and_deterministic(tmp_path):
    scene = build_box_scene()
    path = scene.write_html(tmp_path / "scene.html")
    text = path.read_text(encoding="utf-8")
    assert path.is_absolute() and path.exists()
    assert 0.5e6 < path.stat().st_size < 5e6
    assert not re.search(r"<script[^>]*\bsrc\s*=", text, re.I)
    assert not re.search(r"<link[^>]*\bhref\s*=\s*[\"']?https?:", text, re.I)
    assert "MeshCat.Viewer" in text and "handle_command_bytearray" in text
    kinds = [c["type"] for c in scene.commands()]
    assert kinds.count("set_animation") == 1 and kinds[-1] == "set_animation"
    assert scene.animation_duration == pytest.approx(DURATION)
    # Same scene -> byte-identical page (deterministic uuids).
    assert build_box_scene().write_html(tmp_path / "again.html").read_bytes() == path.read_bytes()


URDF = """<?xml version="1.0"?>
<robot name="toy">
  <link name="base">
    <visual><geometry><box size="0.4 0.2 0.1"/></geometry>
      <material name="blue"><color rgba="0.2 0.4 0.8 1"/></material></visual>
    <visual><origin xyz="0.3 0 0" rpy="0 1.5708 0"/>
      <geometry><cylinder radius="0.05" length="0.2"/></geometry></visual>
    <visual><origin xyz="0 0 0.1"/>
      <geometry><mesh filename="{stl}" scale="2 2 2"/></geometry></visual>
  </link>
  <link name="mast"><visual><geometry><sphere radius="0.1"/></geometry></visual></link>
  <joint name="fix" type="fixed"><parent link="base"/><child link="mast"/>
    <origin xyz="0 0 0.5"/></joint>
</robot>
"""


def test_urdf_primitives_and_placements(tmp_path):
    stl = hector_urdf_path().parents[1] / "meshes" / "quadrotor" / "quadrotor_base.stl"
    urdf = tmp_path / "toy.urdf"
    urdf.write_text(URDF.format(stl=stl))
    scene = Scene()
    assert scene.add_body_urdf("body", urdf, package_dirs=[tmp_path]) == 4
    cmds = scene.commands()
    objects = {c["path"]: c["object"] for c in cmds if c["type"] == "set_object"}
    poses = {c["path"]: np.reshape(c["matrix"], (4, 4)).T for c in cmds
             if c["type"] == "set_transform"}
    kinds = sorted(o["geometries"][0]["type"] for o in objects.values())
    assert kinds == ["BoxGeometry", "CylinderGeometry", "SphereGeometry", "_meshfile"]
    assert all(p.startswith("/meshcat/body/visuals/") for p in objects)
    mast = next(p for p in poses if p.endswith("mast_0"))
    np.testing.assert_allclose(poses[mast][:3, 3], [0, 0, 0.5], atol=1e-9)
    box = next(o for o in objects.values() if o["geometries"][0]["type"] == "BoxGeometry")
    assert box["materials"][0]["color"] == 0x3366CC
    mesh = next(o for o in objects.values() if o["geometries"][0]["type"] == "_meshfile")
    np.testing.assert_allclose(np.reshape(mesh["object"]["matrix"], (4, 4)).diagonal(),
                               [2, 2, 2, 1])
    # The hector STL has all-zero facet normals (renders black): they are recomputed.
    stl_bytes = mesh["geometries"][0]["data"].data
    normals = np.frombuffer(stl_bytes[84:], dtype=np.dtype([("n", "<f4", 3), ("rest", "V38")]))
    np.testing.assert_allclose(np.linalg.norm(normals["n"], axis=1), 1.0, atol=1e-5)


@needs_chromium
def test_html_renders_scene_and_animation(tmp_path, chromium):
    path = build_box_scene().write_html(tmp_path / "scene.html")
    chromium.open(path.as_uri())
    status = chromium.wait_for("window.plannerViz && window.plannerViz.ready && window.plannerViz")
    n_commands = len(build_box_scene().commands())
    assert status["errors"] == [] and status["applied"] == n_commands
    anim = chromium.evaluate("({duration: viewer.animator.duration, n: viewer.animator.actions"
                             ".length, clip: viewer.animator.actions[0]._clip.duration})")
    assert anim["n"] == 1
    assert anim["duration"] == pytest.approx(DURATION) and anim["clip"] == pytest.approx(DURATION)
    check_camera(chromium, eye=(1.5, -3.5, 2.5), target=TARGET)

    t, Ts = trajectory()
    state = chromium.evaluate(SEEK_AND_READ.format(t=1.0))  # keyframe 20 is at t = 1 s
    np.testing.assert_allclose(state["p"], Ts[20, :3, 3], atol=1e-5)
    yaw = 2 * np.arctan2(state["q"][2], state["q"][3])
    assert yaw == pytest.approx(0.8, abs=1e-4)

    img_mid = chromium.screenshot()
    img_mid.save(tmp_path / "scene_t1.png")
    distinct, red = colour_stats(img_mid)
    assert distinct > 300, "image looks blank"
    assert red > 2000, "obstacle colour not drawn"
    chromium.evaluate(SEEK_AND_READ.format(t=DURATION))
    img_end = chromium.screenshot()
    diff = np.abs(np.asarray(img_end, dtype=int) - np.asarray(img_mid, dtype=int)).sum(axis=2)
    assert np.count_nonzero(diff > 30) > 500, "the body did not move on screen"
    assert chromium.errors() == []
    urls = chromium.requested_urls()
    assert urls and all(u.startswith(("file:", "data:", "blob:", "about:")) for u in urls), urls


@needs_chromium
def test_urdf_body_renders(tmp_path, chromium):
    scene = Scene(title="hector")
    assert scene.add_body_urdf("body", hector_urdf_path()) == 1
    scene.add_sphere("obstacles/0", center=(0.8, 0.6, 0.3), radius=0.25, color=OBSTACLE)
    t, Ts = trajectory(5)
    Ts[:, :3, 3] *= 0.3
    scene.set_animation("body", t, Ts)
    scene.set_camera(eye=(0.9, -1.4, 1.0), target=(0.0, 0.0, 0.2))
    path = scene.write_html(tmp_path / "hector.html")
    assert path.stat().st_size < 5e6
    chromium.open(path.as_uri())
    status = chromium.wait_for("window.plannerViz && window.plannerViz.ready && window.plannerViz")
    assert status["errors"] == [] and status["duration"] == pytest.approx(DURATION)
    chromium.evaluate(SEEK_AND_READ.format(t=0.0))
    n_vertices = chromium.evaluate(
        "viewer.scene_tree.find(['meshcat','body','visuals','0_base_link_0','<object>'])"
        ".object.geometry.attributes.position.count")
    assert n_vertices > 1000, "the hector mesh was not loaded"
    img = chromium.screenshot()
    img.save(tmp_path / "hector.png")
    distinct, red = colour_stats(img)
    assert distinct > 300 and red > 500
    # Hide the mesh: the picture must change where the quadrotor was.
    chromium.evaluate("viewer.set_property(['meshcat','body','visuals'], 'visible', false)")
    diff = np.abs(np.asarray(chromium.screenshot(), dtype=int) - np.asarray(img, dtype=int))
    assert np.count_nonzero(diff.sum(axis=2) > 30) > 1000, "the quadrotor is not visible"
    assert chromium.errors() == []


def _listening(port: int) -> list[str]:
    """Local addresses (hex, as in /proc/net/tcp*) listening on ``port``."""
    out = []
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        if os.path.exists(table):
            for line in Path(table).read_text().splitlines()[1:]:
                local, state = line.split()[1], line.split()[3]
                addr, p = local.split(":")
                if state == "0A" and int(p, 16) == port:
                    out.append(addr)
    return out


@needs_chromium
def test_live_viewer_local_only(chromium):
    if not sys.platform.startswith("linux"):
        pytest.skip("reads /proc/net/tcp")
    scene = build_box_scene()
    viewer = scene.show_live(open_browser=False)
    try:
        assert viewer.url.startswith("http://127.0.0.1:")
        for url in (viewer.url, viewer.zmq_url):
            port = int(re.search(r":(\d+)", url.split("//", 1)[1]).group(1))
            assert _listening(port) == ["0100007F"], (url, _listening(port))
        chromium.open(viewer.url)
        n = len(scene.commands())
        chromium.wait_for(f"window.viewer && viewer.num_messages_received >= {n}")
        assert chromium.evaluate("viewer.animator.duration") == pytest.approx(DURATION)
        assert chromium.evaluate("document.title") == scene.title
        check_camera(chromium, eye=(1.5, -3.5, 2.5), target=TARGET)
        state = chromium.evaluate(SEEK_AND_READ.format(t=1.0))
        np.testing.assert_allclose(state["p"], trajectory()[1][20, :3, 3], atol=1e-5)
        assert colour_stats(chromium.screenshot())[1] > 2000
    finally:
        viewer.close()
    assert viewer.process.poll() is not None
