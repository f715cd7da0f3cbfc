"""The planners' colours (app/palette.py) stay apart for colour-blind researchers."""

from __future__ import annotations

import itertools

import numpy as np

from app.palette import PLANNER_COLOURS, bgr, hex_colour

# Machado, Oliveira and Fernandes (2009): dichromat vision (severity 1) on linear RGB
DICHROMAT = {
    "protan": [[0.152286, 1.052583, -0.204868], [0.114503, 0.786281, 0.099216], [-0.003882, -0.048116, 1.051998]],
    "deutan": [[0.367322, 0.860646, -0.227968], [0.280085, 0.672501, 0.047413], [-0.011820, 0.042940, 0.968881]],
    "tritan": [[1.255528, -0.076749, -0.178779], [-0.078411, 0.930809, 0.147602], [0.004733, 0.691367, 0.303900]],
}
SRGB_TO_XYZ = [[0.4124, 0.3576, 0.1805], [0.2126, 0.7152, 0.0722], [0.0193, 0.1192, 0.9505]]
WHITE = np.array([0.95047, 1.0, 1.08883])


def lab_seen(rgb, vision: str | None) -> np.ndarray:
    """CIELAB of sRGB ``rgb`` as ``vision`` (None: typical) sees it."""
    c = np.asarray(rgb, dtype=float) / 255.0
    lin = np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)
    if vision is not None:
        lin = np.clip(np.asarray(DICHROMAT[vision]) @ lin, 0.0, 1.0)
    t = (np.asarray(SRGB_TO_XYZ) @ lin) / WHITE
    f = np.where(t > 216 / 24389, np.cbrt(t), (24389 / 27 * t + 16) / 116)
    return np.array([116 * f[1] - 16, 500 * (f[0] - f[1]), 200 * (f[1] - f[2])])


def test_no_two_planners_look_alike_to_colour_blind_eyes():
    """The palette before had the demonstrations and GAN-RRT* 6.5 apart (CIE76) for deutan
    vision, RTIRL and NN-RRT* 7.4 for tritan: paths the Compare tab asks to tell apart."""
    gaps = {(a, b, v): float(np.linalg.norm(lab_seen(PLANNER_COLOURS[a], v) - lab_seen(PLANNER_COLOURS[b], v)))
            for a, b in itertools.combinations(PLANNER_COLOURS, 2) for v in (None, *DICHROMAT)}
    closest = min(gaps, key=gaps.get)
    assert gaps[closest] >= 12.0, (closest, gaps[closest])


def test_every_picture_gets_the_same_colour_in_its_own_form():
    for key, (r, g, b) in PLANNER_COLOURS.items():
        assert bgr(key) == (b, g, r)
        assert hex_colour(key) == f"#{r:02x}{g:02x}{b:02x}"


def test_people_look_like_no_planners_path_to_colour_blind_eyes():
    """The people's orange was 2.1 (CIE76) from A*'s orange in the command-line pictures and 3.9
    from RRT*'s red in the app, for dichromat vision: a path through a crowd vanished into it (a
    QA pass of the pictures). Their head is light on the body, so that they are not taken for
    the round pillars (the walls' grey)."""
    from app.palette import PERSON_COLOUR, PERSON_HEAD_COLOUR
    from app.render import OBSTACLE_COLOUR
    from app.scene_view import COLORS

    def gap(a, b):
        return min(float(np.linalg.norm(lab_seen(a, v) - lab_seen(b, v))) for v in (None, *DICHROMAT))

    assert COLORS["person"] == PERSON_COLOUR
    for key, rgb in PLANNER_COLOURS.items():
        assert gap(PERSON_COLOUR, rgb) >= 20.0, key
    assert gap(PERSON_COLOUR, COLORS["keep_out"]) >= 15.0 and gap(PERSON_COLOUR, COLORS["wall"]) >= 20.0
    assert gap(PERSON_COLOUR, OBSTACLE_COLOUR[::-1]) >= 20.0
    assert gap(PERSON_HEAD_COLOUR, PERSON_COLOUR) >= 50.0


def test_every_path_stays_apart_from_a_groups_patch_as_from_the_floor():
    """The app's group patches came in five colours: on the purple one RTIRL's sky blue was 12 (CIE76)
    from it for dichromat eyes, and A*'s orange hard to see on the yellow (a QA pass)."""
    from app.scene_view import COLORS, GROUP_COLOR, GROUP_OPACITY

    floor = np.asarray(COLORS["free"], dtype=float)
    patch = np.round((1 - GROUP_OPACITY) * floor + GROUP_OPACITY * np.asarray(GROUP_COLOR))

    def gap(a, b):
        return min(float(np.linalg.norm(lab_seen(a, v) - lab_seen(b, v))) for v in (None, *DICHROMAT))

    for key, rgb in PLANNER_COLOURS.items():
        assert gap(rgb, patch) >= 30.0, key
    assert gap(patch, floor) >= 8.0  # the patch itself is seen
