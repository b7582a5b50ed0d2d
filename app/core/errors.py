"""Errors a user can act on.

Every error that reaches the command line or a dialog is an ``InputError`` (or a subclass):
its message is one line that names the file, field or landmark at fault. Anything else is a
bug and is reported as such.
"""

from __future__ import annotations


class InputError(ValueError):
    """Bad input from a user: a file, a field, a landmark. ``str(err)`` is the whole message."""


class MeshError(InputError):
    """A mesh file that cannot be read or written."""


class DocumentError(InputError):
    """A JSON document (landmarks, library, project) that does not validate.

    Parameters
    ----------
    source : str
        The file (or a description of where the document came from).
    path : str
        JSON path of the fault, e.g. ``$.expressions[2].zones[0].radius.factor``.
    problem : str
        What is wrong there.
    """

    def __init__(self, source: str, path: str, problem: str):
        self.source = source
        self.path = path
        self.problem = problem
        super().__init__(f"{source}: {path}: {problem}")
