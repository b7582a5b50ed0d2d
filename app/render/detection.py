"""Off-screen renders of a mesh for landmark detection.

The only VTK in the detection path (the maths in :mod:`app.detect` is pure). The detector asks
for views with a :class:`app.detect.camera.Camera`; this sets VTK's camera to exactly that
camera, so a pixel can be cast back onto the mesh with the camera's own maths
(:func:`app.detect.backproject.backproject`).

The mesh is drawn in a skin tone with smooth shading and a light kit, which is what the face
landmarker was trained on (photographs), on a white background.
"""

from __future__ import annotations

import os

import numpy as np

if not os.environ.get("DISPLAY"):  # no X server: render through EGL, without X warnings
    os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")

import pyvista as pv  # noqa: E402

from app.detect.camera import Camera  # noqa: E402

SKIN = (0.86, 0.72, 0.62)


class DetectionRenderer:
    """One off-screen plotter for many views of one mesh.

    Parameters
    ----------
    vertices : (n, 3) float
    faces : (m, 3) int
    size : int
        Default width and height of the images, in pixels (a camera of another size resizes
        the window).

    Use as a context manager, or call :meth:`close`.
    """

    def __init__(self, vertices: np.ndarray, faces: np.ndarray, size: int = 320):
        self.size = int(size)
        faces = np.asarray(faces, dtype=np.int64)
        cells = np.hstack([np.full((len(faces), 1), 3), faces]).ravel()
        self._poly = pv.PolyData(np.asarray(vertices, dtype=np.float64), cells)
        self._poly.point_data["Normals"] = self._poly.compute_normals(
            auto_orient_normals=False, consistent_normals=False, split_vertices=False
        ).point_data["Normals"]
        self._plotter = pv.Plotter(off_screen=True, window_size=(self.size, self.size))
        # No multisampling: it triples the cost of a frame in software GL, and the landmarker
        # works on a downscaled crop anyway.
        self._plotter.ren_win.SetMultiSamples(0)
        self._plotter.set_background("white")
        self._plotter.add_mesh(
            self._poly, color=SKIN, smooth_shading=True, specular=0.15, name="mesh"
        )
        self._plotter.enable_lightkit()

    def render(self, camera: Camera) -> np.ndarray:
        """Render the mesh as ``camera`` sees it.

        Returns
        -------
        (camera.height, camera.width, 3) uint8
            Row 0 at the top.
        """
        if (camera.width, camera.height) != tuple(self._plotter.window_size):
            self._plotter.window_size = (camera.width, camera.height)
        cam = self._plotter.camera
        cam.position = tuple(float(x) for x in camera.position)
        cam.focal_point = tuple(float(x) for x in camera.focal_point)
        cam.up = tuple(float(x) for x in camera.up)
        cam.view_angle = camera.view_angle
        self._plotter.renderer.ResetCameraClippingRange()
        self._plotter.render()
        return np.asarray(self._plotter.screenshot(return_img=True))[:, :, :3].copy()

    def close(self) -> None:
        if self._plotter is not None:
            self._plotter.close()
            self._plotter = None

    def __enter__(self) -> DetectionRenderer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
