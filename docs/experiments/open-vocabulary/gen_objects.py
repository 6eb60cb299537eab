"""Generate grounding receptacles: categories of the novel objects in other looks."""
COLORS = {"white": (0.92, 0.92, 0.90, 1), "blue": (0.22, 0.38, 0.80, 1), "red": (0.80, 0.18, 0.16, 1),
          "green": (0.22, 0.62, 0.28, 1), "yellow": (0.92, 0.80, 0.18, 1), "black": (0.12, 0.12, 0.13, 1),
          "grey": (0.55, 0.55, 0.57, 1), "orange": (0.92, 0.50, 0.12, 1), "purple": (0.50, 0.28, 0.65, 1),
          "transparent": (0.85, 0.92, 1.0, 0.3)}
def c(v): return "[" + ", ".join(f"{x:.2f}" for x in v) + "]"
def dark(v): return tuple(x * 0.9 for x in v[:3]) + (v[3],)
out = ["", "# Grounding objects: other looks of the novel objects' kinds (plates, storage boxes, big",
       "# pencil boxes) and mats. Scenes with them teach the localizer to find an object by its",
       "# name's embedding; the evaluated novel objects (grey plate, transparent storage box, big",
       "# open (blue) pencil box) are not among them."]
plates = ["white", "blue", "red", "green", "yellow", "black", "transparent"]
for col in plates:
    v = COLORS[col]
    out += [f"plate_{col}:", f"  description: {col} plate", "  movable: false",
            "  surface: {center: [0, 0], half: [0.075, 0.075], top: 0.012}", "  yaw: [-3.14, 3.14]", "  geoms:",
            f"    - {{type: cylinder, size: [0.11, 0.004], pos: [0, 0, 0.008], rgba: {c(v)}}}",
            f"    - {{type: cylinder, size: [0.08, 0.004], pos: [0, 0, 0.004], rgba: {c(dark(v))}}}", ""]
for col in ["red", "green", "yellow", "white", "black", "grey"]:
    v = COLORS[col]
    out += [f"storage_box_{col}:", f"  description: {col} storage box", "  movable: false",
            "  container: {half: [0.085, 0.06], floor: 0.004, rim: 0.08}", "  yaw: [-0.5, 0.5]", "  geoms:",
            f"    - {{type: box, size: [0.09, 0.065, 0.002], pos: [0, 0, 0.002], rgba: {c(v)}}}",
            f"    - {{type: box, size: [0.09, 0.0025, 0.04], pos: [0, 0.0625, 0.04], rgba: {c(v)}}}",
            f"    - {{type: box, size: [0.09, 0.0025, 0.04], pos: [0, -0.0625, 0.04], rgba: {c(v)}}}",
            f"    - {{type: box, size: [0.0025, 0.06, 0.04], pos: [0.0875, 0, 0.04], rgba: {c(v)}}}",
            f"    - {{type: box, size: [0.0025, 0.06, 0.04], pos: [-0.0875, 0, 0.04], rgba: {c(v)}}}", ""]
for col in ["red", "green", "yellow", "black", "transparent"]:
    v = COLORS[col]
    out += [f"pencil_box_big_{col}:", f"  description: big {col} pencil box", "  movable: false",
            "  container: {half: [0.122, 0.042], floor: 0.004, rim: 0.05}", "  yaw: [-0.5, 0.5]", "  geoms:",
            f"    - {{type: box, size: [0.13, 0.05, 0.002], pos: [0, 0, 0.002], rgba: {c(v)}}}",
            f"    - {{type: box, size: [0.13, 0.004, 0.025], pos: [0, 0.046, 0.025], rgba: {c(v)}}}",
            f"    - {{type: box, size: [0.13, 0.004, 0.025], pos: [0, -0.046, 0.025], rgba: {c(v)}}}",
            f"    - {{type: box, size: [0.004, 0.042, 0.025], pos: [0.126, 0, 0.025], rgba: {c(v)}}}",
            f"    - {{type: box, size: [0.004, 0.042, 0.025], pos: [-0.126, 0, 0.025], rgba: {c(v)}}}", ""]
for col in ["grey", "purple", "orange", "blue"]:
    v = COLORS[col]
    out += [f"mat_{col}:", f"  description: {col} mat", "  movable: false",
            "  surface: {center: [0, 0], half: [0.07, 0.05], top: 0.004}", "  yaw: [-0.5, 0.5]", "  geoms:",
            f"    - {{type: box, size: [0.08, 0.06, 0.002], pos: [0, 0, 0.002], rgba: {c(v)}}}", ""]
print("\n".join(out))
