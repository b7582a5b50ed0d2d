"""Author the bundled expression library as rules, then record its proportions on the base.

The rules are data; this script is only a readable way to write them (directions are in the
face frame: x towards the subject's left, y up, z out of the face; lengths are in
inter-ocular distances, "iod", unless a measure is named). Run:

    python tools/build_default_library.py            # writes resources/library/default_library.json

FACS action units cited per expression: AU1 inner brow raiser, AU2 outer brow raiser, AU4 brow
lowerer, AU5 upper lid raiser, AU6 cheek raiser, AU7 lid tightener, AU9 nose wrinkler, AU10
upper lip raiser, AU12 lip corner puller, AU15 lip corner depressor, AU17 chin raiser, AU18 lip
pucker, AU20 lip stretcher, AU23 lip tightener, AU25 lips part, AU26 jaw drop, AU43/45 eyes
closed / blink.
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from app.core.resources import DEFAULT_BASE_MESH, DEFAULT_LIBRARY  # noqa: E402
from app.jobs import load_character  # noqa: E402
from app.model.catalog import default_catalog  # noqa: E402
from app.model.cloning import record_library  # noqa: E402
from app.model.library import Library, library_from_dict, save_library  # noqa: E402

SIDES = {"r": -1.0, "l": 1.0}  # sign of x towards the subject's side


def measure(name, kind, landmarks, axis=None, description=None) -> dict:
    """One measure of the library: ``axis`` for the axial kinds, ``description`` when one helps."""
    d = dict(name=name, kind=kind, landmarks=landmarks)
    if axis:
        d["axis"] = axis
    if description:
        d["description"] = description
    return d


def measures() -> list[dict]:
    out = [
        measure("mouth_width", "distance", ["ch_r", "ch_l"], description="corner to corner"),
        measure(
            "mouth_opening", "distance", ["ls", "li"], description="upper to lower lip, midline"
        ),
        measure("upper_lip_height", "axial", ["ls", "sn"], "y", "subnasale above the upper lip"),
        measure("lower_face_height", "axial", ["gn", "sn"], "y", "chin to nose base (jaw drop)"),
        measure(
            "upper_lip_projection",
            "axial",
            ["ex_r", "ls"],
            "z",
            "how far the upper lip stands in front of the eye corners",
        ),
        measure("nose_width", "distance", ["al_r", "al_l"]),
        measure(
            "brow_gap", "distance", ["brm_r", "brm_l"], description="between the inner brow ends"
        ),
        measure(
            "lip_line_tilt",
            "axis_angle",
            ["ch_r", "ch_l"],
            "x",
            "tilt of the corner-to-corner line (asymmetric smiles)",
        ),
        measure(
            "mouth_corner_angle",
            "angle",
            ["ch_r", "sn", "ch_l"],
            description="the mouth seen from the nose base",
        ),
    ]
    for s in SIDES:
        out += [
            measure(
                f"eye_opening_{s}",
                "axial",
                [f"pi_{s}", f"ps_{s}"],
                "y",
                "upper lid above the lower lid; < 0 would mean the lids crossed",
            ),
            measure(f"eye_width_{s}", "distance", [f"en_{s}", f"ex_{s}"]),
            measure(f"brow_height_{s}", "axial", [f"en_{s}", f"sci_{s}"], "y"),
            measure(f"inner_brow_height_{s}", "axial", [f"en_{s}", f"brm_{s}"], "y"),
            measure(f"outer_brow_height_{s}", "axial", [f"ex_{s}", f"brl_{s}"], "y"),
            measure(
                f"corner_height_{s}",
                "axial",
                [f"ch_{s}", f"ex_{s}"],
                "y",
                "mouth corner below the outer eye corner",
            ),
            measure(f"cheek_height_{s}", "axial", [f"chk_{s}", f"ex_{s}"], "y"),
            measure(
                f"corner_to_cheek_{s}",
                "tangential",
                [f"ch_{s}", f"zy_{s}"],
                description="over the skin, mouth corner to zygion (paper's ch-t kind)",
            ),
            measure(f"nostril_lift_{s}", "axial", [f"al_{s}", f"en_{s}"], "y"),
        ]
    return out


def _offset(d, offset):
    """``d`` with ``offset`` (frame, iod) added when there is one."""
    if offset:
        d["offset"] = list(offset)
    return d


def lm(code, offset=None):
    return _offset({"landmark": code}, offset)


def mid(a, b, offset=None):
    return _offset({"midpoint": [a, b]}, offset)


def _zone(zid, centre, radius, falloff, motion, shape, restriction):
    """The zone document both motions share; ``radius`` is in iod."""
    z = {
        "id": zid,
        "centre": centre,
        "radius": {"factor": radius, "measure": "iod"},
        "falloff": falloff,
        "motion": motion,
    }
    if shape:
        z["shape"] = list(shape)
    if restriction:
        z["restriction"] = restriction
    return z


def line(
    zid,
    centre,
    radius,
    direction,
    amount,
    falloff="smoothstep",
    shape=None,
    restriction=None,
    free=False,
    measure="iod",
):
    motion = {
        "type": "line",
        "direction": ({"frame": list(direction)} if not isinstance(direction, dict) else direction),
        "amount": {"factor": amount, "measure": measure},
    }
    z = _zone(zid, centre, radius, falloff, motion, shape, restriction)
    if free:
        z["solve_direction"] = True
    return z


def arc(
    zid, centre, radius, pivot, axis, angle_deg, falloff="smoothstep", shape=None, restriction=None
):
    motion = {"type": "arc", "pivot": pivot, "axis": list(axis), "angle_deg": angle_deg}
    return _zone(zid, centre, radius, falloff, motion, shape, restriction)


def _surface(closer_to, than, within, ramp, centre, softness=None):
    """A surface restriction: the points closer over the skin to ``closer_to`` than to
    ``than``, within ``within`` iod of ``centre``."""
    r = {
        "type": "surface",
        "closer_to": closer_to,
        "than": than,
        "within": {"factor": within, "measure": "iod"},
        "ramp": ramp,
        "centre": centre,
    }
    if softness is not None:
        r["softness"] = softness
    return r


def lower_side(within=0.9, softness=0.25):
    """Points a lower-lip / jaw zone may move: closer over the skin to li than to ls; the
    corners, equally far from both lips, move half-way."""
    return _surface("li", "ls", within, 0.6, {"landmark": "sto"}, softness)


def upper_side(within=0.9):
    return _surface("ls", "li", within, 0.6, {"landmark": "sto"})


def upper_lid(s, within=0.35, softness=0.3):
    """Points an upper-lid zone may move: closer over the skin to ps than to pi. The sides
    blend where they meet, so an eye modelled closed (a slit, no opening) folds smoothly
    instead of tearing along the slit."""
    return _surface(
        f"ps_{s}", f"pi_{s}", within, 0.5, {"midpoint": [f"en_{s}", f"ex_{s}"]}, softness
    )


# -- building blocks (each a list of zones) -------------------------------------------------


def brow(part, code, s, radius, direction, amount):
    """A brow zone ``brow_<part>_<s>`` about landmark ``<code>_<s>``: wide along the brow,
    thin across it."""
    return line(
        f"brow_{part}_{s}", lm(f"{code}_{s}"), radius, direction, amount, shape=(1.0, 0.8, 1.0)
    )


def corners_pull(k=1.0, sides="rl"):
    """AU12: corners up, out and back along the cheek."""
    return [
        line(f"corner_{s}", lm(f"ch_{s}"), 0.42, (0.55 * SIDES[s], 0.75, -0.3), 0.16 * k, free=True)
        for s in sides
    ]


def cheek_raise(k=1.0, sides="rl"):
    """AU6: the cheek lifts towards the lower lid."""
    return [
        line(f"cheek_{s}", lm(f"chk_{s}"), 0.5, (0.1 * SIDES[s], 1.0, 0.15), 0.08 * k)
        for s in sides
    ]


def lower_lid_raise(k=1.0):
    return [
        line(f"lower_lid_{s}", lm(f"pi_{s}"), 0.16, (0, 1, 0.2), 0.035 * k, shape=(1.6, 0.8, 1.0))
        for s in SIDES
    ]


def corners_down(k=1.0):
    """AU15: corners down and a little out."""
    return [
        line(
            f"corner_down_{s}", lm(f"ch_{s}"), 0.4, (0.2 * SIDES[s], -1.0, 0.0), 0.1 * k, free=True
        )
        for s in SIDES
    ]


def brows_up(k=1.0, inner=1.0, outer=1.0):
    """AU1 + AU2: the whole brow lifts."""
    z = []
    for s in SIDES:
        z.append(brow("inner", "brm", s, 0.38, (0, 1, 0), 0.13 * k * inner))
        z.append(brow("mid", "sci", s, 0.4, (0, 1, 0), 0.13 * k))
        z.append(brow("outer", "brl", s, 0.36, (0, 1, 0), 0.1 * k * outer))
    return z


def brows_down_together(k=1.0):
    """AU4: brows lower and draw together."""
    z = []
    for s in SIDES:
        z.append(brow("inner", "brm", s, 0.36, (-0.55 * SIDES[s], -0.8, 0.1), 0.12 * k))
        z.append(brow("mid", "sci", s, 0.36, (-0.2 * SIDES[s], -1.0, 0.0), 0.08 * k))
    return z


def upper_lids_raise(k=1.0):
    """AU5: the upper lid lifts off the eye."""
    return [
        line(
            f"upper_lid_up_{s}",
            lm(f"ps_{s}"),
            0.22,
            (0, 1, 0.1),
            0.04 * k,
            shape=(1.4, 0.8, 1.0),
            restriction=upper_lid(s),
        )
        for s in SIDES
    ]


def upper_lid_close(s, k=1.0):
    """AU45: the upper lid swings down over the eyeball onto the lower lid.

    An arc about the eyeball's centre (behind the middle of the eye opening) follows the
    round eye as a lid does; the zone is wide along the eye and restricted to the upper lid
    side of the opening so the lower lid stays.
    """
    pivot = mid(f"ps_{s}", f"pi_{s}", (0.0, 0.0, -0.16))
    return [
        arc(
            f"lid_{s}",
            lm(f"ps_{s}"),
            0.22,
            pivot,
            (1, 0, 0),
            38.0 * k,
            falloff="smoothstep",
            shape=(1.0, 0.7, 0.8),
            restriction=upper_lid(s),
        )
    ]


def jaw_drop(angle=14.0, lip=1.0):
    """AU26 + AU25: the jaw swings open about a hinge near the ears; the lower lip follows,
    and the upper lip stays (restricted to the lower side of the mouth opening)."""
    hinge = mid("t_r", "t_l", (0.0, -0.15, -0.2))
    return [
        arc(
            "jaw",
            lm("pg"),
            1.25,
            hinge,
            (1, 0, 0),
            angle,
            shape=(1.0, 0.95, 1.0),
            restriction=lower_side(1.1),
        ),
        line("lower_lip", lm("li"), 0.35, (0, -1, 0.15), 0.05 * lip, restriction=lower_side(0.8)),
    ]


def upper_lip_raise(k=1.0):
    """AU10: the upper lip lifts, more at the sides (exposes the teeth in disgust)."""
    return [
        line("upper_lip", lm("ls"), 0.3, (0, 1, 0.1), 0.05 * k, restriction=upper_side(0.6))
    ] + [
        line(
            f"upper_lip_{s}",
            lm(f"cph_{s}"),
            0.3,
            (0.1 * SIDES[s], 1, 0.1),
            0.06 * k,
            restriction=upper_side(0.6),
        )
        for s in SIDES
    ]


def nose_wrinkle(k=1.0):
    """AU9: the alae lift and the nostrils flare."""
    return [
        line(f"nostril_{s}", lm(f"al_{s}"), 0.3, (0.4 * SIDES[s], 1.0, 0.0), 0.045 * k)
        for s in SIDES
    ]


def lip_stretch(k=1.0):
    """AU20: the corners pull straight out towards the ears."""
    return [
        line(f"stretch_{s}", lm(f"ch_{s}"), 0.42, (SIDES[s], -0.15, -0.35), 0.12 * k, free=True)
        for s in SIDES
    ]


def pucker(k=1.0):
    """AU18 + AU22: corners draw in, the lips push forward."""
    z = [
        line(f"pucker_corner_{s}", lm(f"ch_{s}"), 0.4, (-SIDES[s], 0.0, 0.35), 0.14 * k, free=True)
        for s in SIDES
    ]
    z.append(
        line("pucker_upper", lm("ls"), 0.33, (0, -0.1, 1), 0.09 * k, restriction=upper_side(0.5))
    )
    z.append(
        line("pucker_lower", lm("li"), 0.33, (0, 0.1, 1), 0.09 * k, restriction=lower_side(0.5))
    )
    return z


def expressions() -> list[dict]:
    def expr(name, description, zones, steps=12):
        return {"name": name, "description": description, "steps": steps, "zones": zones}

    return [
        expr(
            "happiness",
            "Joy: cheeks raised, lip corners pulled up (AU6 + AU12), lower lids "
            "lifted by the cheeks.",
            cheek_raise() + corners_pull() + lower_lid_raise(),
        ),
        expr(
            "sadness",
            "Inner brows raised (AU1), corners down (AU15), chin raised (AU17).",
            [brow("inner", "brm", s, 0.36, (0.15 * SIDES[s], 1, 0), 0.12) for s in SIDES]
            + [brow("outer", "brl", s, 0.3, (0, -1, 0), 0.04) for s in SIDES]
            + corners_down()
            + [line("chin_up", lm("pg"), 0.45, (0, 1, 0.2), 0.06, restriction=lower_side(1.0))],
        ),
        expr(
            "surprise",
            "Brows up (AU1 + AU2), upper lids up (AU5), jaw dropped with the "
            "lips apart (AU25 + AU26).",
            brows_up(1.1) + upper_lids_raise() + jaw_drop(16.0),
        ),
        expr(
            "anger",
            "Brows lowered and drawn together (AU4), lids tightened (AU7), lips "
            "pressed (AU23), nostrils flared.",
            brows_down_together(1.1)
            + [
                line(
                    f"lid_press_{s}",
                    lm(f"ps_{s}"),
                    0.2,
                    (0, -1, 0),
                    0.02,
                    shape=(1.4, 0.8, 1.0),
                    restriction=upper_lid(s),
                )
                for s in SIDES
            ]
            + lower_lid_raise(0.8)
            + nose_wrinkle(0.6)
            + [
                line(
                    "lips_press_upper",
                    lm("ls"),
                    0.3,
                    (0, -1, -0.2),
                    0.025,
                    restriction=upper_side(0.6),
                ),
                line(
                    "lips_press_lower",
                    lm("li"),
                    0.3,
                    (0, 1, -0.2),
                    0.03,
                    restriction=lower_side(0.6),
                ),
            ],
        ),
        expr(
            "disgust",
            "Nose wrinkled (AU9), upper lip raised (AU10), brows lowered (AU4), lower lids up.",
            nose_wrinkle() + upper_lip_raise() + brows_down_together(0.5) + lower_lid_raise(0.8),
        ),
        expr(
            "fear",
            "Brows raised and drawn together (AU1 + AU2 + AU4), upper lids up "
            "(AU5), lips stretched (AU20), jaw slightly dropped (AU26).",
            [brow("inner", "brm", s, 0.36, (-0.35 * SIDES[s], 1, 0), 0.12) for s in SIDES]
            + [brow("mid", "sci", s, 0.38, (0, 1, 0), 0.08) for s in SIDES]
            + upper_lids_raise(1.2)
            + lip_stretch()
            + jaw_drop(7.0, 0.5),
        ),
        expr("smile", "Closed-mouth smile: lip corners pulled up and out (AU12).", corners_pull()),
        expr(
            "eye_blink_left",
            "Left eye closes: the upper lid comes down onto the lower lid (AU45).",
            upper_lid_close("l"),
            steps=16,
        ),
        expr("eye_blink_right", "Right eye closes (AU45).", upper_lid_close("r"), steps=16),
        expr("brow_raise", "Both brows raised (AU1 + AU2).", brows_up()),
        expr("frown", "Brows lowered and knitted (AU4).", brows_down_together()),
        expr("pucker", "Lips pushed forward and drawn in (AU18).", pucker()),
        expr(
            "jaw_open",
            "Jaw dropped, lips apart (AU26 + AU25); the upper lip stays.",
            jaw_drop(20.0, 1.2),
        ),
    ]


def build() -> dict:
    return {
        "format": "expression-cloning/library",
        "version": 1,
        "name": "default",
        "measures": measures(),
        "expressions": expressions(),
    }


def calibrate_blinks(doc: dict, base, aperture: float = 0.06) -> None:
    """Set each blink's lid angle so the lids just meet on the base (the artist's last
    tweak, done by bisection): the eye aperture (upper lid above the lower) ends at
    ``aperture`` of its neutral value, never below zero (crossed lids)."""
    from app.model.cloning import record_expression

    for e in doc["expressions"]:
        if not e["name"].startswith("eye_blink_"):
            continue
        side = "l" if e["name"].endswith("left") else "r"
        zone = e["zones"][0]
        lo, hi = 5.0, 80.0
        for _ in range(30):
            zone["motion"]["angle_deg"] = 0.5 * (lo + hi)
            lib = library_from_dict(doc, "calibration", default_catalog())
            rec = record_expression(lib.expression(e["name"]), base, lib).expression
            if rec.proportions[f"eye_opening_{side}"] > aperture:
                lo = zone["motion"]["angle_deg"]
            else:
                hi = zone["motion"]["angle_deg"]
        zone["motion"]["angle_deg"] = round(0.5 * (lo + hi), 2)


def _unit_for(centre: dict, what: str) -> str | None:
    """The local measure a zone's radius or amount should scale with on other faces."""
    code = centre.get("landmark") or centre["midpoint"][0]
    stem, _, side = code.partition("_")
    if stem in ("ch", "ls", "li", "cph", "sto"):
        return "mouth_width"
    if stem in ("brm", "sci", "brl"):
        return f"eye_width_{side}" if what == "radius" else f"brow_height_{side}"
    if stem in ("ps", "pi"):
        return f"eye_width_{side}" if what == "radius" else f"eye_opening_{side}"
    if stem == "chk":
        return f"corner_height_{side}"
    if stem == "al":
        return "nose_width"
    if stem == "pg":
        return "lower_face_height"
    return None


def localise_units(doc: dict, base) -> None:
    """Re-express radii and amounts written in iod in the local measure of each feature.

    On the base nothing changes (factor × iod = factor' × measure there); on another face a
    mouth zone then scales with that face's mouth, a brow zone with its eyes, a jaw with its
    lower face: the paper's radius rules "based on distance of points".
    """
    from app.model.cloning import NeutralValues

    lib = library_from_dict(doc, "units", default_catalog())
    values = NeutralValues(base, lib)
    for e in doc["expressions"]:
        for z in e["zones"]:
            targets = [("radius", z["radius"])]
            if z["motion"]["type"] == "line" and z["motion"]["amount"]["measure"] == "iod":
                targets.append(("amount", z["motion"]["amount"]))
            for what, scaled in targets:
                if scaled.get("measure", "iod") != "iod":
                    continue
                unit = _unit_for(z["centre"], what)
                if unit is None:
                    continue
                scaled["factor"] = round(scaled["factor"] * values["iod"] / values[unit], 6)
                scaled["measure"] = unit


def main(out=DEFAULT_LIBRARY, base_mesh=DEFAULT_BASE_MESH, base_landmarks=None) -> Library:
    base = load_character(base_mesh, base_landmarks, "base_face")
    doc = build()
    localise_units(doc, base)
    calibrate_blinks(doc, base)
    lib = library_from_dict(doc, "tools/build_default_library.py", default_catalog())
    lib, refused = record_library(lib, base)
    for why in refused.values():
        print("refused:", why)
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    save_library(out, lib)
    print(
        f"{out}: {len(lib.measures)} measures, {len(lib.expressions)} expressions recorded "
        f"on {base.name}"
    )
    return lib


if __name__ == "__main__":
    args = sys.argv[1:]
    main(*args) if args else main()
