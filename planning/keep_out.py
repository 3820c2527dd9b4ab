"""The table, the floor and the net as the safety layer's keep-out boxes (`robots.safety.KeepOutBox`).

`robots` knows no table: its safety layer takes the boxes as configuration. They are built here,
once, from the table's dimensions (`prediction.table`, DESIGN.md's world frame: origin at the
centre of the playing surface, z up), and the planner (its `safety` config and its IK's height
rows), the simulated arm's driver (`sim.trial`) and the bridge all use these:

* "table": the volume below the playing surface over the table, down to the floor (the racket and
  the links stay above the surface);
* "floor": a layer `FLOOR_LAYER_M` thick on the floor, 40 m wide;
* "net": the net and its posts, `NET_HALF_THICKNESS_M` either side of x = 0, up to the net's top.
"""

from __future__ import annotations

from prediction.table import FLOOR_Z_M, HALF_LENGTH_M, HALF_WIDTH_M, NET_HEIGHT_M, NET_LENGTH_M
from robots.safety import KeepOutBox, SafetyConfig

FLOOR_LAYER_M = 0.10  # [m] kept above the floor
FLOOR_HALF_WIDTH_M = 20.0  # [m] the floor box's half extent in x and y
NET_HALF_THICKNESS_M = 0.02  # [m] the net box's half extent in x (net and posts)


def table_keep_out() -> tuple[KeepOutBox, ...]:
    """The keep-out boxes of the table, the floor and the net (see the module docstring)."""
    hx, hy, floor, w = HALF_LENGTH_M, HALF_WIDTH_M, FLOOR_Z_M, FLOOR_HALF_WIDTH_M
    net_x, net_y = NET_HALF_THICKNESS_M, NET_LENGTH_M / 2
    return (
        KeepOutBox(name="table", lo=(-hx, -hy, floor), hi=(hx, hy, 0.0)),
        KeepOutBox(name="floor", lo=(-w, -w, floor - 1.0), hi=(w, w, floor + FLOOR_LAYER_M)),
        KeepOutBox(name="net", lo=(-net_x, -net_y, floor), hi=(net_x, net_y, NET_HEIGHT_M)),
    )


def table_safety() -> SafetyConfig:
    """The safety layer's default rules with the table's keep-out boxes."""
    return SafetyConfig(keep_out=table_keep_out())
