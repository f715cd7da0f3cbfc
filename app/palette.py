"""The planners' colours: one palette for every picture of their paths (the researcher's Compare
and Data tabs, `ganrrt eval`'s charts and overlays, the study report's charts, `ganrrt plan`'s
picture), so a planner looks the same wherever a researcher meets it.

Okabe and Ito's colour-blind-safe palette, with a dark grey for RRT. An accessibility pass
simulated the palette this replaced for protan, deutan and tritan vision (Machado et al. 2009,
full severity, CIEDE2000): A* and NN-RRT* came within 3.3 of each other, the demonstrations and
GAN-RRT* within 5.5. With this one no two entries come within 10.9 for any of the three.

Also the pages' own colours (the buttons'), chosen so that their labels reach WCAG AA's 4.5:1.
"""

from __future__ import annotations

PLANNER_COLOURS: dict[str, tuple[int, int, int]] = {  # RGB
    "demo": (0, 114, 178),      # blue
    "rrt": (90, 90, 90),        # dark grey
    "astar": (230, 159, 0),     # orange
    "rrt*": (213, 94, 0),       # vermilion
    "rtirl": (86, 180, 233),    # sky blue
    "nn-rrt*": (0, 158, 115),   # bluish green
    "gan-rrt*": (204, 121, 167),  # reddish purple
}
PLANNER_NAMES = {"rrt": "RRT", "astar": "A*", "rrt*": "RRT*", "rtirl": "RTIRL", "nn-rrt*": "NN-RRT*",
                 "gan-rrt*": "GAN-RRT*"}
"""How the pages, reports and pictures name each planner (with a word for the demonstrations
beside them: ``researcher_scene.PLANNER_LABELS``, ``study_stats.PLANNER_LABELS``)."""
COLOUR_NAMES = {"demo": "blue", "rrt": "grey", "astar": "orange", "rrt*": "red", "rtirl": "sky blue",
                "nn-rrt*": "green", "gan-rrt*": "pink"}
"""What the Compare tab's toggles call each colour."""


PERSON_COLOUR = (90, 40, 10)
"""The people's bodies in every picture (RGB; a dark brown): no planner's colour comes within 20
of it (CIE76, typical and dichromat vision), nor the walls'. The oranges before were 2.1 from
A*'s orange (the command-line pictures) and 3.9 from RRT*'s red (the app) for colour-blind eyes,
so a path through a crowd vanished into it."""
PERSON_HEAD_COLOUR = (235, 205, 170)
"""A person's head, light on the dark body (the app; the pictures draw a body and a nose)."""


START_COLOUR = (110, 110, 110)
"""The start in every picture (RGB; grey: the robot stands on it in the app)."""
GOAL_COLOUR = (40, 170, 70)
"""The goal's disc (the app draws it at GOAL_OPACITY: 1.7:1 on the floor as drawn, so its rim says where it
ends). The command-line pictures drew a green start and a red goal, so green meant the start in one and the
goal in the other (a QA pass)."""
GOAL_RIM_COLOUR = (20, 120, 50)
"""The goal's rim: 5.3:1 on the floor (WCAG's 3:1 for the graphics a picture needs)."""

GROUP_COLOUR = (220, 205, 170)
"""Every conversation group's patch (sand, drawn half transparent): five colours before, of which the
purple left RTIRL's sky blue 12 (CIE76, dichromat vision) from it and the yellow made A*'s orange hard to
see; on this one every planner's path stays 31 or more from it (35 from the floor), and the patch 9 from the
floor. The command-line pictures drew lavender ones, under GAN-RRT*'s pink (a QA pass)."""
GROUP_EDGE_COLOUR = (140, 110, 60)
"""The pictures' rim round a group's patch (a darker sand)."""


BRAND_COLOUR = (20, 80, 185)
"""The page's primary colour, which viser's buttons are filled with (a shade of it: (37, 108, 231)
for this one): white labels on it reach 4.8:1, WCAG AA's 4.5:1 for text; the (30, 100, 230) before
gave (75, 131, 235) at 3.7:1, and Mantine's named "blue" (34, 139, 230) 3.6:1, which the app's
main buttons no longer ask for (measured in chromium from the rendered buttons)."""
DANGER_COLOUR = (201, 42, 42)
"""Buttons that stop, skip or delete (Mantine's red 9): white labels on it have 5.5:1; Mantine's named
"red" (250, 82, 82), which they asked for before, 3.3:1 (measured in chromium). A colour given as
RGB fills the button as given, a named one takes its shade 6."""


def bgr(key: str) -> tuple[int, int, int]:
    """OpenCV's order of ``key``'s colour (black for a name not in the palette)."""
    r, g, b = PLANNER_COLOURS.get(key, (0, 0, 0))
    return b, g, r


def hex_colour(key: str) -> str:
    """``#rrggbb`` of ``key``'s colour, for matplotlib."""
    return "#{:02x}{:02x}{:02x}".format(*PLANNER_COLOURS.get(key, (0, 0, 0)))


PANEL_CHART_POINTS = 15.0
"""Not a colour, but the pictures' look too: points of the text of a chart drawn for the researcher
page's panel (the Evaluation and Studies tabs). A chart 5.5 inches wide at 110 dpi is shown about
360 px wide there, so its 15-point labels are about 14 px high and its "small" ones 12 px (drawn
for a page, 10-point text came out 6-7 px, a five-scenario Likert chart's 3 px)."""


def slant_tick_labels(ax, degrees: float) -> None:
    """A matplotlib chart's x tick labels slanted by ``degrees``, each ending under its bar
    (centred, long names ran into their neighbours')."""
    ax.tick_params(axis="x", rotation=degrees)
    for label in ax.get_xticklabels():
        label.set_horizontalalignment("right")
        label.set_rotation_mode("anchor")
