"""The ground floor every other package stands on: errors, the mesh, progress, resources.

Nothing here imports Qt, VTK or pyvista, and nothing above ``app.deform`` (see the floor plan in
the README).
"""
