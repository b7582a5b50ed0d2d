"""The candidate zones a capture chooses from, as rules on the base's landmarks.

Centred on landmarks and on points derived from them (midpoints and face-frame offsets); lids
and lips restricted to their own side of the mesh's opening; lids and jaw with arc motions
about the eyeball centre and the jaw hinge.
"""

from __future__ import annotations

from app.model.rules import Direction, PointRef, Restriction, Scaled, ZoneRule

SIDES = {"r": -1.0, "l": 1.0}  # sign of the face frame's x towards the subject's side
# The eyeball centre behind the eye fissure and the jaw hinge in front of the ears, as offsets
# in the face frame (iod units). Anthropometric estimates; the fit adapts the zones around them.
EYE_CENTRE_OFFSET = (0.0, 0.03, -0.12)
JAW_HINGE_OFFSET = (0.0, -0.05, 0.08)
# The axis a whole lid turns about: behind the middle of the eye opening (the default
# library's blink).
LID_PIVOT_OFFSET = (0.0, 0.0, -0.16)


# Restrictions blend the two sides where they meet away from the opening (no crease across
# the cheeks), see Restriction.softness.
LIP_SOFTNESS = 0.3
LID_SOFTNESS = 0.2


def _lm(code, offset=None) -> PointRef:
    return PointRef((code,), tuple(offset) if offset else (0.0, 0.0, 0.0))


def _mid(a, b, offset=None) -> PointRef:
    return PointRef((a, b), tuple(offset) if offset else (0.0, 0.0, 0.0))


def _surface(
    closer, than, centre: PointRef, within: float, ramp: float, softness: float
) -> Restriction:
    return Restriction(
        "surface",
        (closer, than),
        within=Scaled(within),
        ramp=ramp,
        centre=centre,
        softness=softness,
    )


def upper_lid(s: str) -> Restriction:
    """Points on the upper lid's side of the eye opening, around the eye."""
    return _surface(f"ps_{s}", f"pi_{s}", _mid(f"en_{s}", f"ex_{s}"), 0.32, 0.5, LID_SOFTNESS)


def lower_lid(s: str) -> Restriction:
    return _surface(f"pi_{s}", f"ps_{s}", _mid(f"en_{s}", f"ex_{s}"), 0.32, 0.5, LID_SOFTNESS)


def upper_lip(within: float = 0.42, softness: float | None = None) -> Restriction:
    """Points on the upper lip's side of the mouth opening, around the mouth."""
    return _surface(
        "ls", "li", _lm("sto"), within, 0.6, LIP_SOFTNESS if softness is None else softness
    )


def lower_lip(within: float = 0.42, softness: float | None = None) -> Restriction:
    return _surface(
        "li", "ls", _lm("sto"), within, 0.6, LIP_SOFTNESS if softness is None else softness
    )


def _rule(
    zid, centre, radius, shape=None, falloff="smoothstep", restriction=None, arc=None
) -> ZoneRule:
    common = dict(
        id=zid,
        centre=centre,
        radius=Scaled(radius),
        falloff=falloff,
        shape=tuple(shape) if shape else None,
        restriction=restriction,
    )
    if arc is None:
        return ZoneRule(
            motion="line",
            direction=Direction("frame", (0.0, 1.0, 0.0)),
            amount=Scaled(0.0),
            **common,
        )
    pivot, axis = arc
    return ZoneRule(motion="arc", pivot=pivot, axis=tuple(axis), angle_deg=0.0, **common)


def eye_centre(s: str) -> PointRef:
    return _mid(f"en_{s}", f"ex_{s}", EYE_CENTRE_OFFSET)


def jaw_hinge() -> PointRef:
    return _mid("t_r", "t_l", JAW_HINGE_OFFSET)


def candidate_rules() -> list[ZoneRule]:
    """The candidate zones a capture chooses from (amounts and angles 0).

    Readable ids say where each zone sits; ``*_arc`` zones rotate (lids about the eyeball
    centre, jaw about the hinge), the others translate. Radii are in iod units and are refined
    by the fit within a factor 0.6-1.7.
    """
    out: list[ZoneRule] = []
    add = out.append
    for s, sx in SIDES.items():
        eye = (eye_centre(s), (1.0, 0.0, 0.0))
        ul, ll = upper_lid(s), lower_lid(s)
        lid = (1.0, 0.8, 1.0)
        # The upper lid has no small zones of its own: it turns over the eye as a whole
        # (the arc below). Small zones along it fitted a sculpt's lid a little closer, but
        # on a face with another eyeball they moved the lid into the ball or creased it.
        for name, centre in (
            ("mid", _lm(f"pi_{s}")),
            ("in", _mid(f"pi_{s}", f"en_{s}")),
            ("out", _mid(f"pi_{s}", f"ex_{s}")),
        ):
            add(_rule(f"lid_lower_{name}_{s}_arc", centre, 0.12, lid, restriction=ll, arc=eye))
            add(_rule(f"lid_lower_{name}_{s}", centre, 0.12, lid, restriction=ll))
        # the whole lid turning over the eye, as the default library's blink does (written in
        # the eye's width, see FEATURE_UNITS)
        hinge = (_mid(f"ps_{s}", f"pi_{s}", LID_PIVOT_OFFSET), (1.0, 0.0, 0.0))
        for name, code, radius, side in (("upper", "ps", 0.3, ul), ("lower", "pi", 0.24, ll)):
            add(
                _rule(
                    f"eyelid_{name}_{s}_arc",
                    _lm(f"{code}_{s}"),
                    radius,
                    (1.0, 0.7, 0.8),
                    restriction=side,
                    arc=hinge,
                )
            )
        add(_rule(f"eye_inner_{s}", _lm(f"en_{s}"), 0.1))
        add(_rule(f"eye_outer_{s}", _lm(f"ex_{s}"), 0.12))
        add(_rule(f"orbit_upper_{s}", _lm(f"os_{s}"), 0.18, (1.0, 0.7, 1.0), restriction=ul))
        add(_rule(f"orbit_lower_{s}", _lm(f"or_{s}"), 0.2, (1.0, 0.7, 1.0), restriction=ll))
        brow = (1.0, 0.7, 1.0)
        add(_rule(f"brow_inner_{s}", _lm(f"brm_{s}"), 0.22, brow))
        add(_rule(f"brow_mid_{s}", _lm(f"sci_{s}"), 0.25, brow))
        add(_rule(f"brow_outer_{s}", _lm(f"brl_{s}"), 0.22, brow))
        add(_rule(f"brow_inner_mid_{s}", _mid(f"brm_{s}", f"sci_{s}"), 0.2, brow))
        add(_rule(f"brow_outer_mid_{s}", _mid(f"sci_{s}", f"brl_{s}"), 0.2, brow))
        add(_rule(f"temple_{s}", _lm(f"ft_{s}"), 0.3))
        add(_rule(f"forehead_{s}", _mid(f"sci_{s}", f"ft_{s}"), 0.28))
        add(_rule(f"nose_wing_{s}", _lm(f"al_{s}"), 0.12))
        add(_rule(f"nose_crease_{s}", _lm(f"ac_{s}"), 0.1))
        add(_rule(f"nostril_{s}", _lm(f"sbal_{s}"), 0.1))
        add(_rule(f"nose_side_{s}", _mid(f"al_{s}", "n"), 0.15))
        add(_rule(f"cheek_{s}", _lm(f"chk_{s}"), 0.3))
        add(_rule(f"cheekbone_{s}", _lm(f"zy_{s}"), 0.35))
        add(_rule(f"cheek_lower_{s}", _mid(f"chk_{s}", f"ch_{s}"), 0.25))
        add(_rule(f"nasolabial_upper_{s}", _mid(f"chk_{s}", f"al_{s}"), 0.2))
        add(_rule(f"nasolabial_{s}", _mid(f"ch_{s}", f"al_{s}"), 0.18))
        add(_rule(f"cheek_outer_{s}", _mid(f"chk_{s}", f"zy_{s}"), 0.25))
        add(_rule(f"masseter_{s}", _mid(f"zy_{s}", f"go_{s}"), 0.35))
        add(_rule(f"lip_upper_peak_{s}", _lm(f"cph_{s}"), 0.1, restriction=upper_lip()))
        add(_rule(f"lip_upper_side_{s}", _lm(f"lsl_{s}"), 0.1, restriction=upper_lip()))
        add(
            _rule(
                f"lip_upper_corner_{s}", _mid(f"lsl_{s}", f"ch_{s}"), 0.1, restriction=upper_lip()
            )
        )
        add(_rule(f"lip_lower_side_{s}", _lm(f"lil_{s}"), 0.1, restriction=lower_lip()))
        add(
            _rule(
                f"lip_lower_corner_{s}", _mid(f"lil_{s}", f"ch_{s}"), 0.1, restriction=lower_lip()
            )
        )
        add(_rule(f"lip_upper_broad_{s}", _lm(f"cph_{s}"), 0.25, restriction=upper_lip(0.6, 0.15)))
        add(_rule(f"lip_lower_broad_{s}", _lm(f"lil_{s}"), 0.25, restriction=lower_lip(0.6, 0.15)))
        add(_rule(f"mouth_corner_{s}", _lm(f"ch_{s}"), 0.13))
        add(_rule(f"mouth_corner_wide_{s}", _lm(f"ch_{s}", (0.1 * sx, 0.0, -0.04)), 0.25))
        add(_rule(f"jaw_side_{s}", _mid(f"go_{s}", "pg"), 0.35, restriction=lower_lip(0.5)))
        add(_rule(f"jaw_angle_{s}", _lm(f"go_{s}"), 0.35))
        add(_rule(f"ear_{s}", _lm(f"t_{s}"), 0.35))
        add(_rule(f"ear_front_{s}", _mid(f"t_{s}", f"zy_{s}"), 0.3))
        add(_rule(f"ear_lower_{s}", _mid(f"t_{s}", f"go_{s}"), 0.35))
        add(_rule(f"temple_side_{s}", _lm(f"t_{s}", (0.0, 0.35, 0.1)), 0.4))
        add(_rule(f"behind_ear_{s}", _lm(f"t_{s}", (0.0, -0.05, -0.3)), 0.45))
        add(_rule(f"neck_side_{s}", _lm(f"go_{s}", (-0.05 * sx, -0.4, -0.1)), 0.45))
        add(_rule(f"cheek_broad_{s}", _mid(f"zy_{s}", f"ch_{s}"), 0.55))
        add(
            _rule(
                f"jaw_side_{s}_arc",
                _mid(f"go_{s}", "pg"),
                0.45,
                restriction=lower_lip(0.5),
                arc=(jaw_hinge(), (1.0, 0.0, 0.0)),
            )
        )
    add(_rule("glabella", _lm("g"), 0.2))
    add(_rule("forehead", _mid("g", "tr"), 0.35))
    add(_rule("nasion", _lm("n"), 0.15))
    add(_rule("nose_tip", _lm("prn"), 0.15))
    add(_rule("nose_bridge", _mid("n", "prn"), 0.2))
    add(_rule("subnasale", _lm("sn"), 0.12))
    add(_rule("philtrum", _mid("sn", "ls"), 0.12, restriction=upper_lip()))
    add(_rule("lip_upper", _lm("ls"), 0.1, restriction=upper_lip()))
    add(_rule("lip_upper_inner", _lm("sto"), 0.1, restriction=upper_lip()))
    add(_rule("lip_lower", _lm("li"), 0.1, restriction=lower_lip()))
    add(_rule("lip_upper_broad", _lm("ls"), 0.25, restriction=upper_lip(0.6, 0.15)))
    add(_rule("lip_lower_broad", _lm("li"), 0.25, restriction=lower_lip(0.6, 0.15)))
    add(_rule("lip_lower_fold", _lm("sl"), 0.15, restriction=lower_lip()))
    add(_rule("chin", _lm("pg"), 0.25, restriction=lower_lip(0.5)))
    add(_rule("chin_lower", _lm("gn"), 0.3, restriction=lower_lip(0.5)))
    add(_rule("under_chin", _lm("gn", (0.0, -0.25, -0.3)), 0.4))
    add(_rule("neck_front", _lm("gn", (0.0, -0.55, -0.45)), 0.5))
    add(_rule("crown", _lm("tr", (0.0, 0.2, -0.3)), 0.6))
    # Broad zones for the small motion sculpted shapes spread over the whole head.
    add(_rule("face_broad", _mid("n", "sn"), 0.9))
    add(_rule("upper_face_broad", _lm("g"), 0.8))
    add(_rule("lower_face_broad", _lm("sto"), 0.8))
    add(_rule("head_broad", _mid("t_r", "t_l"), 1.3))
    for s in SIDES:
        add(_rule(f"side_broad_{s}", _lm(f"zy_{s}"), 0.8))
    hinge = (jaw_hinge(), (1.0, 0.0, 0.0))
    add(_rule("jaw_arc", _lm("pg"), 0.6, restriction=lower_lip(0.5), arc=hinge))
    add(_rule("jaw_lower_arc", _lm("gn"), 0.6, restriction=lower_lip(0.5), arc=hinge))
    add(_rule("jaw_broad_arc", _lm("pg"), 1.0, restriction=lower_lip(1.0), arc=hinge))
    add(_rule("lip_lower_arc", _lm("li"), 0.3, restriction=lower_lip(), arc=hinge))
    add(_rule("lip_lower_fold_arc", _lm("sl"), 0.3, restriction=lower_lip(), arc=hinge))
    return out


# ------------------------------------------------------------------------------------------
# Options, results
# ------------------------------------------------------------------------------------------


def _side_restrictions() -> list[Restriction]:
    out = [upper_lip(), lower_lip()]
    for s in SIDES:
        out += [upper_lid(s), lower_lid(s)]
    return out
