"""The openings' default lid angles, in a module of their own so that the command line can
show them in its help without importing the openings' machinery (``app.model.openings``)."""

# How far the opened lids are turned apart by default (degrees): upper raised, lower lowered.
EYE_ANGLE = 14.0
LOWER_ANGLE = 4.0
