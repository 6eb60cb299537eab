"""Generate grounding receptacles: categories of the novel objects in other looks.

Each kind's geometry (geoms, surface or container, yaw range) is the catalog's own entry
(plate, storage_box, pencil_box_big in src/intentionvla/sim/objects.yaml), recoloured: a
geom coloured like the entry's first keeps the new colour, a differently shaded one gets it
darkened by 0.9 (the plate's inner disc). Mats are a new kind, one flat box."""
from pathlib import Path

import yaml

CATALOG = Path(__file__).resolve().parents[3] / "src/intentionvla/sim/objects.yaml"
COLORS = {"white": (0.92, 0.92, 0.90, 1), "blue": (0.22, 0.38, 0.80, 1), "red": (0.80, 0.18, 0.16, 1),
          "green": (0.22, 0.62, 0.28, 1), "yellow": (0.92, 0.80, 0.18, 1), "black": (0.12, 0.12, 0.13, 1),
          "grey": (0.55, 0.55, 0.57, 1), "orange": (0.92, 0.50, 0.12, 1), "purple": (0.50, 0.28, 0.65, 1),
          "transparent": (0.85, 0.92, 1.0, 0.3)}
MAT = {"movable": False, "surface": {"center": [0, 0], "half": [0.07, 0.05], "top": 0.004}, "yaw": [-0.5, 0.5],
       "geoms": [{"type": "box", "size": [0.08, 0.06, 0.002], "pos": [0, 0, 0.002], "rgba": [1, 1, 1, 1]}]}
# name prefix, the kind's catalog entry (or MAT), description pattern, colours
KINDS = [("plate", "plate", "{} plate", ["white", "blue", "red", "green", "yellow", "black", "transparent"]),
         ("storage_box", "storage_box", "{} storage box", ["red", "green", "yellow", "white", "black", "grey"]),
         ("pencil_box_big", "pencil_box_big", "big {} pencil box", ["red", "green", "yellow", "black", "transparent"]),
         ("mat", None, "{} mat", ["grey", "purple", "orange", "blue"])]


def fmt(v) -> str:
    return "[" + ", ".join(f"{x:g}" for x in v) + "]"


def recoloured(base: dict, colour: tuple) -> list[dict]:
    first = base["geoms"][0]["rgba"]
    shade = lambda g: 1.0 if g["rgba"] == first else 0.9  # noqa: E731
    return [{**g, "rgba": [round(x * shade(g), 2) for x in colour[:3]] + [colour[3]]} for g in base["geoms"]]


def entry(name: str, description: str, base: dict, colour: tuple) -> list[str]:
    place = "surface" if "surface" in base else "container"
    lines = [f"{name}:", f"  description: {description}", "  movable: false",
             f"  {place}: " + yaml.safe_dump(base[place], default_flow_style=True).strip(), f"  yaw: {fmt(base['yaw'])}",
             "  geoms:"]
    lines += [f"    - {{type: {g['type']}, size: {fmt(g['size'])}, pos: {fmt(g['pos'])}, rgba: {fmt(g['rgba'])}}}"
              for g in recoloured(base, colour)]
    return lines + [""]


catalog = yaml.safe_load(CATALOG.read_text())
out = ["", "# Grounding objects: other looks of the novel objects' kinds (plates, storage boxes, big",
       "# pencil boxes) and mats. Scenes with them teach the localizer to find an object by its",
       "# name's embedding; the evaluated novel objects (grey plate, transparent storage box, big",
       "# open (blue) pencil box) are not among them."]
for prefix, kind, description, colours in KINDS:
    for colour in colours:
        out += entry(f"{prefix}_{colour}", description.format(colour), catalog[kind] if kind else MAT, COLORS[colour])
print("\n".join(out))
