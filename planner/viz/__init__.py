"""Visualisation layer for planner results, independent of the solver.

Everything here takes plain arrays (positions [m], times [s], 4x4 homogeneous
transforms) and produces meshcat scenes, either as a self-contained HTML file
(:meth:`Scene.write_html`, no server, no network) or in a live meshcat server
on 127.0.0.1 (:meth:`Scene.show_live`). Import ``planner.viz`` explicitly:
``import planner`` never imports meshcat.

Example:
    >>> from planner.viz import Scene
    >>> scene = Scene(title="demo")
    >>> scene.add_body_box("body", size=(0.4, 0.3, 0.1))
    >>> scene.add_sphere("obstacles/0", center=(1, 0, 0), radius=0.3)
    >>> path = scene.write_html("demo.html")  # doctest: +SKIP
"""

from planner.viz.scene import Scene, example_robot_data_share, hector_urdf_path

__all__ = ["Scene", "example_robot_data_share", "hector_urdf_path"]
