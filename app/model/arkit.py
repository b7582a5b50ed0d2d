"""ARKit's 52 blendshape names, as Apple spells them, and how other spellings map onto them.

Face-capture pipelines (ARKit, Live Link Face, MediaPipe's blendshape scores, the engines that
read them) drive exactly these 52 shapes by these names. Live Link Face writes them capitalised
(``EyeBlinkLeft``); :func:`arkit_name` reads either spelling, and the ICT Face Model's
(``eyeBlink_L``).
"""

from __future__ import annotations

from app.model.mirror import mirror_name

#: The 52 names in the order of ARKit's documentation and Live Link Face's CSV columns.
ARKIT_NAMES: tuple[str, ...] = (
    "eyeBlinkLeft",
    "eyeLookDownLeft",
    "eyeLookInLeft",
    "eyeLookOutLeft",
    "eyeLookUpLeft",
    "eyeSquintLeft",
    "eyeWideLeft",
    "eyeBlinkRight",
    "eyeLookDownRight",
    "eyeLookInRight",
    "eyeLookOutRight",
    "eyeLookUpRight",
    "eyeSquintRight",
    "eyeWideRight",
    "jawForward",
    "jawRight",
    "jawLeft",
    "jawOpen",
    "mouthClose",
    "mouthFunnel",
    "mouthPucker",
    "mouthRight",
    "mouthLeft",
    "mouthSmileLeft",
    "mouthSmileRight",
    "mouthFrownLeft",
    "mouthFrownRight",
    "mouthDimpleLeft",
    "mouthDimpleRight",
    "mouthStretchLeft",
    "mouthStretchRight",
    "mouthRollLower",
    "mouthRollUpper",
    "mouthShrugLower",
    "mouthShrugUpper",
    "mouthPressLeft",
    "mouthPressRight",
    "mouthLowerDownLeft",
    "mouthLowerDownRight",
    "mouthUpperUpLeft",
    "mouthUpperUpRight",
    "browDownLeft",
    "browDownRight",
    "browInnerUp",
    "browOuterUpLeft",
    "browOuterUpRight",
    "cheekPuff",
    "cheekSquintLeft",
    "cheekSquintRight",
    "noseSneerLeft",
    "noseSneerRight",
    "tongueOut",
)

_BY_LOWER = {n.lower(): n for n in ARKIT_NAMES}


def arkit_name(name: str) -> str | None:
    """The ARKit spelling of ``name`` (``EyeBlinkLeft``, ``eyeblinkleft``, ``eyeBlink_L``),
    or ``None`` when it is not one of the 52."""
    key = name.strip()
    if key.endswith(("_L", "_R")):
        key = key[:-2] + ("Left" if key[-1] == "L" else "Right")
    return _BY_LOWER.get(key.lower())


def is_left(name: str) -> bool:
    """Whether an ARKit name is the subject's left of a left/right pair."""
    return name.endswith("Left") and mirror_name(name) in _BY_LOWER.values()


def pairs() -> list[tuple[str, str]]:
    """The left/right pairs, ``(left, right)``, in :data:`ARKIT_NAMES` order of the left."""
    return [(n, mirror_name(n)) for n in ARKIT_NAMES if is_left(n)]
