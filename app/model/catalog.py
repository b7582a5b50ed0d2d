"""The landmark catalog: which landmarks exist, what they are called and who mirrors whom.

The catalog is data (``resources/landmarks/catalog.json``), not code; this module loads and
validates it. A catalog that is malformed is a :class:`~app.core.errors.DocumentError` naming the
JSON path at fault, never a half-built :class:`Catalog`.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import Any

from app.core.errors import DocumentError
from app.model.schema import document_schema, format_json_path, read_json, validate

CATALOG_FORMAT = "expression-cloning/landmark-catalog"
CATALOG_VERSION = 1

#: ``resources/`` sits next to the ``app`` package; found from this file, never from the cwd.
DEFAULT_CATALOG_PATH = (
    Path(__file__).resolve().parents[2] / "resources" / "landmarks" / "catalog.json"
)

SIDES = ("right", "left", "midline")
REGIONS = ("forehead", "brow", "eye", "nose", "mouth", "chin", "cheek", "jaw", "ear")

# The suffix is what a user sees, so it has to agree with the side the data claims.
_SUFFIX_SIDE = {"_r": "right", "_l": "left"}

CATALOG_SCHEMA: dict[str, Any] = document_schema(
    CATALOG_FORMAT,
    CATALOG_VERSION,
    required=["landmarks"],
    properties={
        "landmarks": {
            "type": "array",
            "minItems": 1,
            "items": {
                "type": "object",
                "required": ["code", "name", "description", "side", "mirror", "region"],
                "additionalProperties": False,
                "properties": {
                    "code": {"type": "string", "pattern": r"^[a-z][a-z0-9]*(_[rl])?$"},
                    "name": {"type": "string", "minLength": 1},
                    "description": {"type": "string", "minLength": 1},
                    "side": {"enum": list(SIDES)},
                    "mirror": {"type": ["string", "null"]},
                    "region": {"enum": list(REGIONS)},
                },
            },
        },
    },
)


def check_version(doc: Any, supported: int, source: str) -> None:
    """Refuse a document written by a newer program with a message saying so.

    The schema would reject it too, but as "2 was expected", which tells a user nothing.
    """
    version = doc.get("version") if isinstance(doc, dict) else None
    if type(version) is int and version > supported:
        raise DocumentError(
            source, "$.version", f"version {version} is newer than this program reads ({supported})"
        )


@dataclass(frozen=True)
class Landmark:
    """The definition of one landmark (not its position on a model).

    Parameters
    ----------
    code : str
        Farkas code, with ``_r`` / ``_l`` for the subject's right / left, e.g. ``ex_r``.
    name : str
        Human name, e.g. ``exocanthion (right)``.
    description : str
        Where to click, written for an artist.
    side : {"right", "left", "midline"}
        The subject's side.
    mirror : str or None
        Code of the mirror partner; ``None`` for midline landmarks.
    region : str
        One of :data:`REGIONS`.
    """

    code: str
    name: str
    description: str
    side: str
    mirror: str | None
    region: str

    @property
    def is_paired(self) -> bool:
        return self.mirror is not None


class Catalog:
    """An ordered, validated set of landmark definitions, looked up by code.

    Iteration yields :class:`Landmark` in catalog order; ``code in catalog`` and
    ``catalog[code]`` work by code, ``catalog[i]`` by position.

    Use :func:`load_catalog` or :func:`default_catalog` rather than building one directly; the
    constructor checks the same semantic rules but raises ``ValueError`` without a JSON path.

    Parameters
    ----------
    landmarks : iterable of Landmark
        In the order the application offers them.
    """

    def __init__(self, landmarks: Iterable[Landmark]):
        self._landmarks = tuple(landmarks)
        self._index = {lm.code: i for i, lm in enumerate(self._landmarks)}
        problem = _first_semantic_problem(self._landmarks)
        if problem is not None:
            raise ValueError(problem[1])

    def __len__(self) -> int:
        return len(self._landmarks)

    def __getitem__(self, key: str | int) -> Landmark:
        """``catalog["ex_r"]`` by code, or ``catalog[0]`` by position."""
        if isinstance(key, str):
            try:
                return self._landmarks[self._index[key]]
            except KeyError:
                raise KeyError(f"unknown landmark code {key!r}") from None
        return self._landmarks[key]

    def __iter__(self) -> Iterator[Landmark]:
        return iter(self._landmarks)

    def __contains__(self, code: object) -> bool:
        return code in self._index

    def __repr__(self) -> str:
        return f"Catalog({len(self)} landmarks)"

    @property
    def codes(self) -> tuple[str, ...]:
        """All codes in catalog order."""
        return tuple(lm.code for lm in self._landmarks)

    def index(self, code: str) -> int:
        """Position of ``code`` in catalog order (``KeyError`` if unknown)."""
        try:
            return self._index[code]
        except KeyError:
            raise KeyError(f"unknown landmark code {code!r}") from None

    def mirror_of(self, code: str) -> str | None:
        """The mirror partner of ``code``, or ``None`` for a midline landmark.

        Raises
        ------
        KeyError
            If ``code`` is not in the catalog.
        """
        return self[code].mirror

    def in_region(self, region: str) -> tuple[str, ...]:
        """Codes of the landmarks in ``region``, in catalog order."""
        return tuple(lm.code for lm in self._landmarks if lm.region == region)


def _first_semantic_problem(landmarks: Sequence[Landmark]) -> tuple[list, str] | None:
    """Return ``(json path parts, problem)`` for the first rule broken, else ``None``.

    Shared by the loader (which turns it into a ``DocumentError``) and ``Catalog`` itself, so
    a catalog built in code obeys the same rules as one read from a file.
    """
    first_at: dict[str, int] = {}
    for i, lm in enumerate(landmarks):
        if lm.code in first_at:
            return (
                ["landmarks", i, "code"],
                f"duplicate landmark code {lm.code!r} (first at $.landmarks[{first_at[lm.code]}])",
            )
        first_at[lm.code] = i

    by_code = {lm.code: lm for lm in landmarks}
    for i, lm in enumerate(landmarks):
        suffix = lm.code[-2:]
        expected_side = _SUFFIX_SIDE.get(suffix, "midline")
        if lm.side != expected_side:
            return (
                ["landmarks", i, "side"],
                f"{lm.code!r} is {lm.side!r} but its code says {expected_side!r} "
                "(paired codes end in _r / _l, midline codes have no suffix)",
            )
        if lm.side == "midline":
            if lm.mirror is not None:
                return (
                    ["landmarks", i, "mirror"],
                    f"midline landmark {lm.code!r} must have mirror null, not {lm.mirror!r}",
                )
            continue
        expected_mirror = lm.code[:-2] + ("_l" if suffix == "_r" else "_r")
        if lm.mirror != expected_mirror:
            return (
                ["landmarks", i, "mirror"],
                f"the mirror of {lm.code!r} must be {expected_mirror!r}, not {lm.mirror!r}",
            )
        partner = by_code.get(lm.mirror)
        if partner is None:
            return (
                ["landmarks", i, "mirror"],
                f"mirror {lm.mirror!r} of {lm.code!r} is not in the catalog",
            )
        if partner.mirror != lm.code:
            return (
                ["landmarks", i, "mirror"],
                f"{lm.code!r} names {lm.mirror!r} as its mirror, "
                f"but {lm.mirror!r} names {partner.mirror!r}",
            )
    return None


def catalog_from_dict(doc: Any, source: str) -> Catalog:
    """Validate a parsed catalog document and build the :class:`Catalog`.

    Parameters
    ----------
    doc : object
        The parsed JSON document.
    source : str
        Where it came from, for messages.

    Raises
    ------
    DocumentError
        With the JSON path of the first fault (structure first, then the semantic rules:
        unique codes, ``_r``/``_l`` suffix agrees with ``side``, mirrors exist and are symmetric).
    """
    check_version(doc, CATALOG_VERSION, source)
    validate(doc, CATALOG_SCHEMA, source)
    landmarks = [Landmark(**entry) for entry in doc["landmarks"]]
    problem = _first_semantic_problem(landmarks)
    if problem is not None:
        raise DocumentError(source, format_json_path(problem[0]), problem[1])
    return Catalog(landmarks)


def load_catalog(path: str | os.PathLike[str] | None = None) -> Catalog:
    """Read and validate a landmark catalog.

    Parameters
    ----------
    path : path-like, optional
        Defaults to :data:`DEFAULT_CATALOG_PATH`, the catalog shipped with the application.

    Returns
    -------
    Catalog

    Raises
    ------
    DocumentError
        If the file cannot be read, is not JSON or does not validate.
    """
    path = DEFAULT_CATALOG_PATH if path is None else Path(path)
    return catalog_from_dict(read_json(path, "landmark catalog"), os.fspath(path))


@cache
def default_catalog() -> Catalog:
    """The shipped catalog, loaded once per process."""
    return load_catalog()
