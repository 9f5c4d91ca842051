"""Self-contained HTML export of recorded meshcat commands.

meshcat's own ``Visualizer.static_html()`` asks a running server for its
scene tree and inlines ``viewer/dist/main.min.js`` plus one
``fetch("data:...;base64,...")`` per command. This module does the same
without any server: the commands are msgpack-packed bytes (exactly what the
meshcat server forwards over its websocket), embedded as base64 strings and
replayed synchronously and in order with
``viewer.handle_command_bytearray(...)`` into ``new MeshCat.Viewer(...)``.

The page needs no network and no server: open it from disk in any browser.
After the replay, ``window.plannerViz`` reports
``{ready, applied, errors, duration}`` (``duration`` of the animation in [s]).

Both this page and the live page (:func:`live_page_html`, served by
:mod:`planner.viz.live`) run :data:`CAMERA_HOOK_JS`, which points the orbit
controls at the ``plannerTarget`` property of ``/Cameras/default`` (meshcat
0.3.2 has no command for the camera target).
"""

from __future__ import annotations

import base64
import html
import json
import pathlib
from typing import Iterable

#: Makes the orbit controls look at/orbit ``/Cameras/default``'s ``plannerTarget``
#: ([x, y, z] in meshcat world coordinates [m]) after every handled command.
CAMERA_HOOK_JS = """
function plannerCameraHook(viewer) {
  var applied = null, controls = null;
  function apply() {
    var t = viewer.scene_tree.find(["Cameras", "default"]).object.plannerTarget;
    if (t && (t !== applied || viewer.controls !== controls)) {
      applied = t; controls = viewer.controls;
      viewer.controls.target.set(t[0], t[2], -t[1]);  // meshcat z-up -> three.js y-up
      viewer.controls.update();
      viewer.set_dirty();
    }
  }
  var handle = viewer.handle_command.bind(viewer);
  viewer.handle_command = function (cmd) { handle(cmd); apply(); };
  return apply;
}
"""

_HEAD = """<!DOCTYPE html>
<html>
<head>
<meta charset="utf-8">
<meta name="generator" content="planner.viz (meshcat {meshcat_version} viewer)">
<title>{title}</title>
<style>
  body {{ margin: 0; overflow: hidden; }}
  #meshcat-pane {{ width: 100vw; height: 100vh; overflow: hidden; }}
  #planner-title {{ position: absolute; left: 8px; top: 6px; z-index: 10;
    font: 14px sans-serif; color: #fff; text-shadow: 0 0 3px #000; pointer-events: none; }}
</style>
</head>
<body>
<div id="planner-title">{title}</div>
<div id="meshcat-pane"></div>
"""

_STATIC_BODY = """<script>
{viewer_js}
</script>
<script id="planner-commands" type="application/json">{commands_json}</script>
<script>
{camera_hook}
(function () {{
  var status = {{ready: false, applied: 0, errors: [], duration: 0}};
  window.plannerViz = status;
  var viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));
  window.viewer = viewer;
  plannerCameraHook(viewer);
  var commands = JSON.parse(document.getElementById("planner-commands").textContent);
  for (var i = 0; i < commands.length; i++) {{
    try {{
      var raw = atob(commands[i]);
      var bytes = new Uint8Array(raw.length);
      for (var j = 0; j < raw.length; j++) bytes[j] = raw.charCodeAt(j);
      viewer.handle_command_bytearray(bytes);
      status.applied += 1;
    }} catch (e) {{
      status.errors.push("command " + i + ": " + e);
      console.error("planner.viz: command", i, e);
    }}
  }}
  status.duration = viewer.animator.duration;
  status.ready = true;
}})();
</script>
</body>
</html>
"""

_LIVE_BODY = """<script src="main.min.js"></script>
<script>
{camera_hook}
var viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));
plannerCameraHook(viewer);
viewer.connect();
</script>
</body>
</html>
"""


def _meshcat_version() -> str:
    import importlib.metadata

    try:
        return importlib.metadata.version("meshcat")
    except importlib.metadata.PackageNotFoundError:  # pragma: no cover - odd installs
        return "?"


def viewer_js_path() -> pathlib.Path:
    """Return the path of the meshcat viewer bundle shipped in the meshcat wheel."""
    import meshcat

    path = pathlib.Path(meshcat.viewer_assets_path()) / "dist" / "main.min.js"
    if not path.is_file():
        raise FileNotFoundError(f"meshcat viewer bundle not found: {path}")
    return path


def _inline_script(js: str) -> str:
    """Make ``js`` safe inside an inline ``<script>`` element."""
    return js.replace("</script", "<\\/script").replace("<!--", "<\\!--")


def render_html(packed_commands: Iterable[bytes], title: str = "planner") -> str:
    """Build the HTML text of a page that replays ``packed_commands``.

    Args:
        packed_commands: msgpack-packed meshcat commands, in replay order.
        title: Page title, also shown in the top-left corner.

    Returns:
        The complete HTML document (viewer JS inlined, about 0.9 MB + data).
    """
    encoded = [base64.b64encode(bytes(c)).decode("ascii") for c in packed_commands]
    head = _HEAD.format(meshcat_version=html.escape(_meshcat_version()), title=html.escape(title))
    return head + _STATIC_BODY.format(
        viewer_js=_inline_script(viewer_js_path().read_text(encoding="utf-8")),
        # base64 strings contain no '<', so the JSON cannot close the script.
        commands_json=json.dumps(encoded, separators=(",", ":")),
        camera_hook=CAMERA_HOOK_JS,
    )


def live_page_html(title: str = "planner") -> str:
    """HTML of the live viewer page: meshcat's ``/static/main.min.js`` + websocket.

    Args:
        title: Page title.

    Returns:
        A page meant to be served at ``/static/`` by a meshcat server.
    """
    head = _HEAD.format(meshcat_version=html.escape(_meshcat_version()), title=html.escape(title))
    return head + _LIVE_BODY.format(camera_hook=CAMERA_HOOK_JS)


def write_html(packed_commands: Iterable[bytes], path: str | pathlib.Path,
               title: str = "planner") -> pathlib.Path:
    """Write the self-contained page of :func:`render_html` to ``path``.

    Args:
        packed_commands: msgpack-packed meshcat commands, in replay order.
        path: Output file; parent folders are created.
        title: Page title.

    Returns:
        The absolute path of the written file.
    """
    path = pathlib.Path(path).expanduser().resolve()
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(render_html(packed_commands, title=title), encoding="utf-8")
    return path
