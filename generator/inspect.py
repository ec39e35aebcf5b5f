"""Human-readable rendering of a model description (``twinguard inspect``)."""

from __future__ import annotations


def format_description(d: dict) -> str:
    lines = [f"{d['file']}: {d['type'].upper()}"]
    lines.append("constants:")
    if not d["constants"]:
        lines.append("  (none)")
    for c in d["constants"]:
        state = f"= {c['value']}" if c["defined"] else "undefined"
        lines.append(f"  {c['name']} : {c['type']} {state}")
    lines.append(f"parameters: {', '.join(d['parameters']) if d['parameters'] else '(none)'}")
    for m in d["modules"]:
        lines.append(f"module {m['name']} ({m['commands']} commands):")
        for v in m["variables"]:
            rng = f"[{v['range'][0]}..{v['range'][1]}]" if v["range"] else "bool"
            lines.append(f"  {v['name']} : {rng} init {v['init']}")
    lines.append("labels:")
    for lab in d["labels"]:
        lines.append(f"  \"{lab['name']}\" = {lab['expression']}")
    lines.append(f"reward structures: {', '.join(d['reward_structures']) if d['reward_structures'] else '(none)'}")
    if d.get("size"):
        s = d["size"]
        kind = "parametric MDP" if s["parametric"] else "MDP"
        lines.append(f"built {kind}: {s['states']} states, {s['transitions']} transitions, {s['choices']} choices "
                     f"({s['build_seconds']:.2f} s)")
    return "\n".join(lines)
