"""Automatic landmark detection on human-like faces (MediaPipe Face Landmarker).

No VTK here: views are rendered by :mod:`app.render.detection` (or any callable with the same
signature) and the maths of casting detections back onto the mesh and gating them is pure.
"""
