"""Meshcat views of the skeleton (meshcat is imported lazily)."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from .urdf import default_urdf_path, skeleton_to_urdf


def _meshcat_visualizer(urdf_text_or_path: str | Path, *, open_browser: bool = False):
    """A Pinocchio MeshcatVisualizer over the skeleton's URDF visual primitives."""
    try:
        import meshcat  # noqa: F401
        import pinocchio as pin
        from pinocchio.visualize import MeshcatVisualizer
    except ImportError as exc:  # pragma: no cover - meshcat is a dependency
        raise RuntimeError("the viewer needs meshcat: pip install meshcat") from exc
    path = Path(urdf_text_or_path)
    if path.is_file():
        model, collision, visual = pin.buildModelsFromUrdf(str(path), [], pin.JointModelFreeFlyer())
    else:
        import tempfile

        with tempfile.NamedTemporaryFile("w", suffix=".urdf", delete=False) as fh:
            fh.write(str(urdf_text_or_path))
        model, collision, visual = pin.buildModelsFromUrdf(fh.name, [], pin.JointModelFreeFlyer())
    viz = MeshcatVisualizer(model, collision, visual)
    viz.initViewer(open=open_browser)
    viz.loadViewerModel(rootNodeName="gaitkit")
    return viz


def view_skeleton(q: np.ndarray | None = None, *, skel=None, hold: bool = True) -> str:
    """Show the skeleton in meshcat; returns the viewer URL.  Blocks until Ctrl-C if ``hold``."""
    import pinocchio as pin

    source = default_urdf_path() if skel is None and default_urdf_path().is_file() else skeleton_to_urdf(
        skel if skel is not None else __import__("gaitkit.skeleton", fromlist=["build_skeleton"]).build_skeleton())
    viz = _meshcat_visualizer(source)
    if q is None:
        q = pin.neutral(viz.model)
        from .skeleton import build_skeleton

        q[2] = (skel or build_skeleton()).pelvis_height
    viz.display(q)
    url = viz.viewer.url()
    if hold:
        print(f"meshcat viewer at {url} (Ctrl-C to quit)")
        try:
            while True:
                time.sleep(1.0)
        except KeyboardInterrupt:
            pass
    return url
