"""Measures, zone rules and expressions as data (DESIGN sections 3 and 4).

Everything here is plain data with a JSON form; nothing is ever a code string. A rule says how
to build a zone on *any* landmarked model: its centre is a landmark (or a midpoint, with an
offset in the face frame), its radius and amount are ``factor × measure`` on that model, its
direction is a face-frame vector or points towards / away from a landmark.

Parsing (``*_from_dict``) assumes the document passed the JSON schema in
:mod:`app.model.schema`; cross-reference checks (landmark codes, measure names) happen in
:mod:`app.model.library`.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

from app.deform.measures import ARITY, NEEDS_AXIS

FRAME_AXES = ("x", "y", "z")


@dataclass(frozen=True)
class MeasureDef:
    """A named measure on landmarks: ``kind`` is one of the five of the paper."""

    name: str
    kind: str
    landmarks: tuple[str, ...]
    axis: str | None = None
    description: str = ""

    def to_dict(self) -> dict:
        d = {"name": self.name, "kind": self.kind, "landmarks": list(self.landmarks)}
        if self.axis is not None:
            d["axis"] = self.axis
        if self.description:
            d["description"] = self.description
        return d

    @classmethod
    def from_dict(cls, d: dict) -> MeasureDef:
        return cls(
            d["name"], d["kind"], tuple(d["landmarks"]), d.get("axis"), d.get("description", "")
        )

    def arity_ok(self) -> bool:
        return len(self.landmarks) == ARITY[self.kind] and (
            (self.axis is not None) == (self.kind in NEEDS_AXIS)
        )


@dataclass(frozen=True)
class Scaled:
    """``factor × measure``, evaluated on each model's own neutral measures.

    ``measure`` may be ``"iod"``: the inter-ocular distance that scales the face frame.
    """

    factor: float
    measure: str = "iod"

    def to_dict(self) -> dict:
        return {"factor": self.factor, "measure": self.measure}

    @classmethod
    def from_dict(cls, d: dict) -> Scaled:
        return cls(float(d["factor"]), d.get("measure", "iod"))


@dataclass(frozen=True)
class PointRef:
    """A point derived from landmarks: a landmark or a midpoint, plus a frame offset.

    ``offset`` is in face-frame coordinates, in units of ``offset_unit`` (a measure name, or
    ``"iod"``).
    """

    landmarks: tuple[str, ...]
    offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    offset_unit: str = "iod"

    def to_dict(self) -> dict:
        d: dict = (
            {"landmark": self.landmarks[0]}
            if len(self.landmarks) == 1
            else {"midpoint": list(self.landmarks)}
        )
        if any(self.offset):
            d["offset"] = list(self.offset)
            d["offset_unit"] = self.offset_unit
        return d

    @classmethod
    def from_dict(cls, d: dict) -> PointRef:
        lms = (d["landmark"],) if "landmark" in d else tuple(d["midpoint"])
        return cls(
            lms,
            tuple(float(v) for v in d.get("offset", (0.0, 0.0, 0.0))),
            d.get("offset_unit", "iod"),
        )


@dataclass(frozen=True)
class Direction:
    """A direction: a face-frame vector, or towards / away from a landmark."""

    kind: str  # "frame" | "towards" | "away_from"
    vector: tuple[float, float, float] | None = None
    landmark: str | None = None

    def to_dict(self) -> dict:
        if self.kind == "frame":
            return {"frame": list(self.vector)}
        return {self.kind: self.landmark}

    @classmethod
    def from_dict(cls, d: dict) -> Direction:
        if "frame" in d:
            return cls("frame", tuple(float(v) for v in d["frame"]))
        kind = "towards" if "towards" in d else "away_from"
        return cls(kind, landmark=d[kind])


@dataclass(frozen=True)
class Restriction:
    """Limits which points a zone may move, decided on the neutral positions.

    ``kind = "surface"``: a point may move when, over the mesh surface, it is closer to
    ``landmarks[0]`` than to ``landmarks[1]`` (e.g. ``ls`` vs ``li``: the upper lip side of
    the mouth opening). This follows the mesh's own opening, so the lower lip is apart from
    the upper lip even where a plane would cut wrongly.

    ``kind = "plane"``: a point may move when it lies on the ``keep`` side ("above" or
    "below", along the face frame's ``y``) of the plane through three landmarks.

    ``within`` limits the restriction to a region around ``centre`` (default: the mean of the
    landmarks): outside ``within × (1 + ramp)`` points are free again, with a smooth ramp in
    between so that there is no crease where the region ends.

    ``softness`` (surface kind only) blends the two sides where they meet: with the relative
    surface-distance difference ``q = (d_other - d_keep) / (d_other + d_keep)`` in [-1, 1],
    the weight rises smoothly from 0 at ``q = -softness`` to 1 at ``q = softness``. At a
    mouth corner (equally far from both lips) a jaw zone then moves the corner half-way, as
    the commissure does, instead of tearing the corner open.
    """

    kind: str
    landmarks: tuple[str, ...]
    keep: str = "above"
    within: Scaled | None = None
    ramp: float = 0.5
    centre: PointRef | None = None
    softness: float = 0.0

    def to_dict(self) -> dict:
        d: dict = {"type": self.kind}
        if self.kind == "surface":
            d["closer_to"], d["than"] = self.landmarks
        else:
            d["through"] = list(self.landmarks)
            d["keep"] = self.keep
        if self.within is not None:
            d["within"] = self.within.to_dict()
            d["ramp"] = self.ramp
        if self.centre is not None:
            d["centre"] = self.centre.to_dict()
        if self.softness:
            d["softness"] = self.softness
        return d

    @classmethod
    def from_dict(cls, d: dict) -> Restriction:
        if d["type"] == "surface":
            lms = (d["closer_to"], d["than"])
        else:
            lms = tuple(d["through"])
        within = Scaled.from_dict(d["within"]) if "within" in d else None
        centre = PointRef.from_dict(d["centre"]) if "centre" in d else None
        return cls(
            d["type"],
            lms,
            d.get("keep", "above"),
            within,
            float(d.get("ramp", 0.5)),
            centre,
            float(d.get("softness", 0.0)),
        )


@dataclass(frozen=True)
class ZoneRule:
    """How to build one zone of an expression on any model.

    ``motion = "line"``: move along ``direction`` by ``amount``. ``motion = "arc"``: rotate by
    ``angle_deg`` about ``axis`` (face frame) through ``pivot``. ``shape`` gives ellipsoid
    semi-axes along the face-frame axes as multiples of the radius (``None``: a sphere).
    ``solve_direction`` lets the cloning solve tilt the direction, not just scale the amount.
    """

    id: str
    centre: PointRef
    radius: Scaled
    motion: str = "line"
    direction: Direction | None = None
    amount: Scaled | None = None
    pivot: PointRef | None = None
    axis: tuple[float, float, float] | None = None
    angle_deg: float = 0.0
    falloff: str = "linear"
    shape: tuple[float, float, float] | None = None
    restriction: Restriction | None = None
    solve_direction: bool = False

    def to_dict(self) -> dict:
        d: dict = {"id": self.id, "centre": self.centre.to_dict(), "radius": self.radius.to_dict()}
        if self.shape is not None:
            d["shape"] = list(self.shape)
        d["falloff"] = self.falloff
        if self.motion == "line":
            d["motion"] = {
                "type": "line",
                "direction": self.direction.to_dict(),
                "amount": self.amount.to_dict(),
            }
        else:
            d["motion"] = {
                "type": "arc",
                "pivot": self.pivot.to_dict(),
                "axis": list(self.axis),
                "angle_deg": self.angle_deg,
            }
        if self.restriction is not None:
            d["restriction"] = self.restriction.to_dict()
        if self.solve_direction:
            d["solve_direction"] = True
        return d

    @classmethod
    def from_dict(cls, d: dict) -> ZoneRule:
        m = d["motion"]
        common = dict(
            id=d["id"],
            centre=PointRef.from_dict(d["centre"]),
            radius=Scaled.from_dict(d["radius"]),
            falloff=d.get("falloff", "linear"),
            shape=tuple(float(v) for v in d["shape"]) if "shape" in d else None,
            restriction=Restriction.from_dict(d["restriction"]) if "restriction" in d else None,
            solve_direction=bool(d.get("solve_direction", False)),
        )
        if m["type"] == "line":
            return cls(
                motion="line",
                direction=Direction.from_dict(m["direction"]),
                amount=Scaled.from_dict(m["amount"]),
                **common,
            )
        return cls(
            motion="arc",
            pivot=PointRef.from_dict(m["pivot"]),
            axis=tuple(float(v) for v in m["axis"]),
            angle_deg=float(m["angle_deg"]),
            **common,
        )

    def landmarks_used(self) -> set[str]:
        used = set(self.centre.landmarks)
        if self.direction is not None and self.direction.landmark:
            used.add(self.direction.landmark)
        if self.pivot is not None:
            used |= set(self.pivot.landmarks)
        if self.restriction is not None:
            used |= set(self.restriction.landmarks)
            if self.restriction.centre is not None:
                used |= set(self.restriction.centre.landmarks)
        return used

    def measures_used(self) -> set[str]:
        names = {self.radius.measure, self.centre.offset_unit}
        if self.amount is not None:
            names.add(self.amount.measure)
        if self.pivot is not None:
            names.add(self.pivot.offset_unit)
        if self.restriction is not None and self.restriction.within is not None:
            names.add(self.restriction.within.measure)
        if self.restriction is not None and self.restriction.centre is not None:
            names.add(self.restriction.centre.offset_unit)
        return names


@dataclass(frozen=True)
class Expression:
    """A named list of zone rules plus a step count, and the proportions recorded on the base.

    ``proportions`` maps measure name to the ratio (lengths) or difference in radians
    (angles) measured on the base model with this expression; ``reached`` lists the measures
    the expression changes on the base by more than the cloning tolerance (the ones cloning
    must reproduce); ``held`` the measures its zones move on the base but change by less (a
    clone should leave them about neutral; the solve keeps them with a lower weight).
    """

    name: str
    zones: tuple[ZoneRule, ...]
    steps: int = 10
    description: str = ""
    proportions: dict = field(default_factory=dict)
    reached: tuple[str, ...] = ()
    held: tuple[str, ...] = ()

    def to_dict(self) -> dict:
        d = {
            "name": self.name,
            "description": self.description,
            "steps": self.steps,
            "zones": [z.to_dict() for z in self.zones],
        }
        if self.proportions:
            d["proportions"] = dict(self.proportions)
            d["reached"] = list(self.reached)
            d["held"] = list(self.held)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> Expression:
        return cls(
            d["name"],
            tuple(ZoneRule.from_dict(z) for z in d["zones"]),
            int(d.get("steps", 10)),
            d.get("description", ""),
            {k: float(v) for k, v in d.get("proportions", {}).items()},
            tuple(d.get("reached", ())),
            tuple(d.get("held", ())),
        )

    def landmarks_used(self) -> set[str]:
        out: set[str] = set()
        for z in self.zones:
            out |= z.landmarks_used()
        return out

    def with_proportions(self, proportions: dict, reached, held=()) -> Expression:
        return replace(
            self, proportions=dict(proportions), reached=tuple(reached), held=tuple(held)
        )
