"""The floor above the maths: errors, the mesh (caching ``app.deform``'s structures),
progress and cancellation, bundled resources.

Nothing here imports Qt, VTK or pyvista, and nothing but ``app.deform`` below it (see the floor
plan in the README).
"""
