"""The UAV delivery gridworld (the paper, section 4.1, case 1): scenario validation."""

from __future__ import annotations

from collections import deque

from twinguard.verifier.core import contract

from ._fields import used_parameters
from ._toml import Doc
from .scenario import register_model

# (name, axis, dx, dy) of each move, from the contract's directions
DIRECTIONS = tuple((name, "x" if dx else "y", dx, dy) for name, (dx, dy) in contract.DIRECTIONS.items())


def remaining_mission(context: dict, cell: tuple[int, int], delivered: int) -> int | None:
    """The fewest steps from ``cell`` with ``delivered`` targets done through the remaining targets,
    on the grid of a rendered scenario's ``context`` (the ``shortest_mission`` from the start);
    None when a target cannot be reached."""
    blocked = {tuple(c) for c in context["no_fly"]}
    total, prev = 0, tuple(cell)
    for t in context["targets"][delivered:]:
        d = shortest_path_length(context["width"], context["height"], prev, tuple(t), blocked)
        if d is None:
            return None
        total, prev = total + d, tuple(t)
    return total


def shortest_path_length(width: int, height: int, start, goal, blocked: set) -> int | None:
    """Breadth-first search on the grid avoiding blocked cells; None if unreachable."""
    if start == goal:
        return 0
    seen = {start}
    queue = deque([(start, 0)])
    while queue:
        (x, y), d = queue.popleft()
        for _, _, dx, dy in DIRECTIONS:
            n = (x + dx, y + dy)
            if 0 <= n[0] < width and 0 <= n[1] < height and n not in blocked and n not in seen:
                if n == goal:
                    return d + 1
                seen.add(n)
                queue.append((n, d + 1))
    return None


@register_model("uav_delivery", {"grid"})
def _validate_uav(doc: Doc, fields: dict) -> dict:
    doc.table("grid")
    doc.check_keys("grid", {"width", "height", "start", "targets", "no_fly"})
    w = doc.integer("grid.width", lo=1, hi=200)
    h = doc.integer("grid.height", lo=1, hi=200)
    if w * h < 2:
        raise doc.error("grid.width", "the grid needs at least two cells")
    start = doc.cell("grid.start", doc.get("grid.start"), w, h)
    raw_targets = doc.get("grid.targets")
    if not isinstance(raw_targets, list) or not raw_targets:
        raise doc.error("grid.targets", "must be a non-empty list of cells [[x, y], ...]")
    targets = [doc.cell("grid.targets", t, w, h) for t in raw_targets]
    raw_nofly = doc.get("grid.no_fly", [])
    if not isinstance(raw_nofly, list):
        raise doc.error("grid.no_fly", "must be a list of cells [[x, y], ...]")
    no_fly = []
    for c in raw_nofly:
        cell = doc.cell("grid.no_fly", c, w, h)
        if cell not in no_fly:
            no_fly.append(cell)
    blocked = set(no_fly)
    if start in blocked:
        raise doc.error("grid.start", f"the start cell {list(start)} is a no-fly cell")
    for i, t in enumerate(targets):
        if t in blocked:
            raise doc.error("grid.targets", f"target {i + 1} {list(t)} is a no-fly cell")
    total = 0
    prev = start
    for i, t in enumerate(targets):
        if t == prev:
            raise doc.error(
                "grid.targets",
                f"target {i + 1} {list(t)} is where the UAV already is ({'the start' if i == 0 else f'target {i}'})",
                hint="consecutive cells must differ",
            )
        d = shortest_path_length(w, h, prev, t, blocked)
        if d is None:
            raise doc.error(
                "grid.targets",
                f"target {i + 1} {list(t)} cannot be reached from {list(prev)} without entering a no-fly cell",
            )
        total += d
        prev = t
    directions = []
    for dname, axis, dx, dy in DIRECTIONS:
        guard = {"north": f"y<{h - 1}", "south": "y>0", "east": f"x<{w - 1}", "west": "x>0"}[dname]
        step = "+1" if dx + dy > 0 else "-1"

        def origin(c, dx=dx, dy=dy):
            return (c[0] - dx, c[1] - dy)

        inside = lambda c: 0 <= c[0] < w and 0 <= c[1] < h
        directions.append(
            {
                "name": dname,
                "axis": axis,
                "step": step,
                "guard": guard,
                "nofly_from": [list(origin(c)) for c in no_fly if inside(origin(c))],
                # (k, cell): moving this way from `cell` while k deliveries are done reaches target k+1
                "target_from": [[i, list(origin(t))] for i, t in enumerate(targets) if inside(origin(t))],
            }
        )
    for m in fields["manoeuvres"]:
        if m.move != 1:
            raise doc.error(
                f"manoeuvres.{m.name}.move",
                "the UAV moves one cell per step",
                hint="remove 'move' (it is for the collision-avoidance model)",
            )
    context = {
        "width": w,
        "height": h,
        "start": list(start),
        "targets": [list(t) for t in targets],
        "no_fly": [list(c) for c in no_fly],
        "directions": directions,
        "parameters_used": used_parameters(fields["laws"], fields["manoeuvres"], fields["damage"]),
    }
    z1, z2 = fields["damage"].initial
    levels = (fields["damage"].failure_level - z1 + 1) * (fields["damage"].failure_level - z2 + 1)
    # every cell (a no-fly cell is a crash state) x deliveries x damage levels from the initial ones
    # x the pending sub-step: an upper bound of the reachable states
    states = w * h * (len(targets) + 1) * levels * (len(fields["manoeuvres"]) + 1)
    return {"context": context, "shortest_mission": total, "estimated_states": states}
