# Object catalog of IntentionSim. Sizes in metres; every body's origin is the centre of
# its footprint on the table (z = 0 at the bottom); bounding boxes are computed from the
# geoms. Keys:
#   movable    true: free body the arm can grasp; false: kinematic (mocap) placement body
#   mass       kg (movable objects)
#   grasp      height: grasp height above the bottom; width: extent across the fingers
#              (always the object's local y axis)
#   surface    "on" placement: footprint centre + half sizes (local frame) and top height
#   container  "in" placement: inner half sizes, floor height and rim height
#   yaw        sampling range of the heading (rad) around the table's x axis
#   moving     true: moves once during the episode (a mocap glide to a new pose) before the
#              grasp; or a list of the phases it moves in, once each: reach (before the
#              grasp), carry (a few steps after the target leaves the table)
#   split      test: an object of the frozen test split only (never recorded, never grounded)
#   like       copy every key of another entry, then override
#   kind       what sort of object it is (default: its own name): the object_poses head
#              finds objects by kind (a person's hand is a hand, a white plate a plate)
#   grounding  true: only for the localizer's grounding scenes (other looks of a kind);
#              no task uses it and recordings do not list it
#   geoms      primitives: type box|cylinder|capsule|sphere|ellipsoid, size (MuJoCo
#              half sizes), pos, optional euler (rad, xyz), rgba
phone:
  description: smartphone
  movable: true
  mass: 0.17
  grasp: {height: 0.0045, width: 0.064}
  yaw: [-1.57, 1.57]
  geoms:
    - {type: box, size: [0.0675, 0.032, 0.004], pos: [0, 0, 0.004], rgba: [0.16, 0.16, 0.18, 1]}
    - {type: box, size: [0.062, 0.028, 0.0005], pos: [0, 0, 0.0085], rgba: [0.10, 0.25, 0.55, 1]}
    - {type: cylinder, size: [0.006, 0.0008], pos: [-0.048, 0.014, 0.0003], rgba: [0.05, 0.05, 0.05, 1]}

charger:
  description: wireless charging pad
  movable: false
  surface: {center: [0, 0], half: [0.035, 0.035], top: 0.012}
  yaw: [-3.14, 3.14]
  geoms:
    - {type: cylinder, size: [0.045, 0.006], pos: [0, 0, 0.006], rgba: [0.94, 0.94, 0.92, 1]}
    - {type: cylinder, size: [0.03, 0.0005], pos: [0, 0, 0.012], rgba: [0.75, 0.77, 0.80, 1]}
    - {type: box, size: [0.002, 0.002, 0.0005], pos: [0.038, 0, 0.012], rgba: [0.1, 0.9, 0.2, 1]}
    - {type: box, size: [0.03, 0.0025, 0.0025], pos: [-0.07, 0, 0.0025], rgba: [0.94, 0.94, 0.92, 1]}

glue_stick:
  description: glue stick
  movable: true
  mass: 0.04
  grasp: {height: 0.011, width: 0.022}
  yaw: [-1.57, 1.57]
  geoms:
    - {type: cylinder, size: [0.011, 0.031], pos: [0.016, 0, 0.011], euler: [0, 1.5708, 0], rgba: [0.55, 0.25, 0.78, 1]}
    - {type: cylinder, size: [0.0115, 0.016], pos: [-0.031, 0, 0.011], euler: [0, 1.5708, 0], rgba: [0.96, 0.96, 0.96, 1]}
    - {type: box, size: [0.02, 0.004, 0.0015], pos: [0.016, 0, 0.0015], rgba: [0.55, 0.25, 0.78, 1]}

marker:
  description: marker pen
  movable: true
  mass: 0.02
  grasp: {height: 0.009, width: 0.018}
  yaw: [-1.57, 1.57]
  geoms:
    - {type: cylinder, size: [0.009, 0.048], pos: [0.017, 0, 0.009], euler: [0, 1.5708, 0], rgba: [0.86, 0.12, 0.10, 1]}
    - {type: cylinder, size: [0.0095, 0.018], pos: [-0.048, 0, 0.009], euler: [0, 1.5708, 0], rgba: [0.12, 0.12, 0.12, 1]}
    - {type: box, size: [0.016, 0.003, 0.0015], pos: [-0.045, 0, 0.0015], rgba: [0.12, 0.12, 0.12, 1]}

rag:
  description: folded cleaning rag
  movable: true
  mass: 0.05
  grasp: {height: 0.009, width: 0.054}
  yaw: [-1.57, 1.57]
  geoms:
    - {type: box, size: [0.06, 0.027, 0.0085], pos: [0, 0, 0.0085], rgba: [0.96, 0.78, 0.12, 1]}
    - {type: box, size: [0.058, 0.0015, 0.0005], pos: [0, 0.009, 0.0171], rgba: [0.85, 0.65, 0.08, 1]}

pencil_box:
  description: pencil case
  movable: true
  mass: 0.12
  grasp: {height: 0.02, width: 0.058}
  yaw: [-1.57, 1.57]
  geoms:
    - {type: box, size: [0.095, 0.029, 0.016], pos: [0, 0, 0.016], rgba: [0.18, 0.58, 0.32, 1]}
    - {type: box, size: [0.08, 0.0295, 0.001], pos: [0, 0, 0.026], rgba: [0.85, 0.85, 0.85, 1]}

hand:
  description: human hand model (open palm)
  movable: false
  surface: {center: [0.005, 0], half: [0.05, 0.04], top: 0.022}
  yaw: [2.74, 3.54]
  geoms:
    - {type: box, size: [0.046, 0.042, 0.011], pos: [0, 0, 0.011], rgba: [0.93, 0.76, 0.64, 1]}
    - {type: capsule, size: [0.0085, 0.024], pos: [0.07, 0.03, 0.0095], euler: [0, 1.5708, 0], rgba: [0.93, 0.76, 0.64, 1]}
    - {type: capsule, size: [0.009, 0.028], pos: [0.075, 0.01, 0.0095], euler: [0, 1.5708, 0], rgba: [0.93, 0.76, 0.64, 1]}
    - {type: capsule, size: [0.009, 0.026], pos: [0.073, -0.01, 0.0095], euler: [0, 1.5708, 0], rgba: [0.93, 0.76, 0.64, 1]}
    - {type: capsule, size: [0.008, 0.02], pos: [0.066, -0.03, 0.009], euler: [0, 1.5708, 0], rgba: [0.93, 0.76, 0.64, 1]}
    - {type: capsule, size: [0.0095, 0.022], pos: [0.02, 0.058, 0.0095], euler: [1.5708, 0.6, 0], rgba: [0.93, 0.76, 0.64, 1]}
    - {type: box, size: [0.014, 0.034, 0.0095], pos: [-0.058, 0, 0.0095], rgba: [0.80, 0.62, 0.50, 1]}
  # Other people's hands, for recordings with varied appearances (`sim record
  # --hand-appearances varied`; the geoms above are appearance 0, the only one otherwise).
  # They vary skin tone, left / right hand, palm shape, finger pose and a sleeved forearm.
  appearances:
    - geoms:  # 1: medium tone, left hand, fingers spread
        - {type: box, size: [0.046, 0.042, 0.011], pos: [0, 0, 0.011], rgba: [0.76, 0.56, 0.42, 1]}
        - {type: capsule, size: [0.0085, 0.023], pos: [0.07, -0.034, 0.0095], euler: [0, 1.5708, -0.25], rgba: [0.76, 0.56, 0.42, 1]}
        - {type: capsule, size: [0.009, 0.027], pos: [0.076, -0.012, 0.0095], euler: [0, 1.5708, -0.08], rgba: [0.76, 0.56, 0.42, 1]}
        - {type: capsule, size: [0.009, 0.025], pos: [0.075, 0.01, 0.0095], euler: [0, 1.5708, 0.08], rgba: [0.76, 0.56, 0.42, 1]}
        - {type: capsule, size: [0.008, 0.019], pos: [0.066, 0.032, 0.009], euler: [0, 1.5708, 0.25], rgba: [0.76, 0.56, 0.42, 1]}
        - {type: capsule, size: [0.0095, 0.022], pos: [0.02, -0.058, 0.0095], euler: [1.5708, -0.6, 0], rgba: [0.76, 0.56, 0.42, 1]}
        - {type: box, size: [0.014, 0.034, 0.0095], pos: [-0.058, 0, 0.0095], rgba: [0.70, 0.51, 0.38, 1]}
    - geoms:  # 2: dark tone, right hand, rounded palm, fingers curled, forearm in a grey sleeve
        - {type: ellipsoid, size: [0.05, 0.045, 0.0105], pos: [0, 0, 0.0105], rgba: [0.40, 0.26, 0.18, 1]}
        - {type: capsule, size: [0.0085, 0.018], pos: [0.064, 0.03, 0.009], euler: [0, 1.5708, 0], rgba: [0.40, 0.26, 0.18, 1]}
        - {type: capsule, size: [0.009, 0.021], pos: [0.068, 0.01, 0.009], euler: [0, 1.5708, 0], rgba: [0.40, 0.26, 0.18, 1]}
        - {type: capsule, size: [0.009, 0.02], pos: [0.067, -0.01, 0.009], euler: [0, 1.5708, 0], rgba: [0.40, 0.26, 0.18, 1]}
        - {type: capsule, size: [0.008, 0.016], pos: [0.061, -0.03, 0.0085], euler: [0, 1.5708, 0], rgba: [0.40, 0.26, 0.18, 1]}
        - {type: capsule, size: [0.0095, 0.022], pos: [0.022, 0.06, 0.0095], euler: [1.5708, 0.5, 0], rgba: [0.40, 0.26, 0.18, 1]}
        - {type: box, size: [0.02, 0.032, 0.009], pos: [-0.065, 0, 0.009], rgba: [0.37, 0.24, 0.17, 1]}
        - {type: capsule, size: [0.022, 0.03], pos: [-0.142, 0, 0.022], euler: [0, 1.5708, 0], rgba: [0.36, 0.23, 0.16, 1]}
        - {type: capsule, size: [0.025, 0.01], pos: [-0.19, 0, 0.025], euler: [0, 1.5708, 0], rgba: [0.45, 0.45, 0.48, 1]}
    - geoms:  # 3: tan tone, left hand, fingers together, forearm in a green sleeve
        - {type: box, size: [0.046, 0.041, 0.011], pos: [0, 0, 0.011], rgba: [0.66, 0.47, 0.33, 1]}
        - {type: capsule, size: [0.0085, 0.022], pos: [0.068, -0.027, 0.0095], euler: [0, 1.5708, 0], rgba: [0.66, 0.47, 0.33, 1]}
        - {type: capsule, size: [0.009, 0.027], pos: [0.074, -0.009, 0.0095], euler: [0, 1.5708, 0], rgba: [0.66, 0.47, 0.33, 1]}
        - {type: capsule, size: [0.009, 0.025], pos: [0.073, 0.009, 0.0095], euler: [0, 1.5708, 0], rgba: [0.66, 0.47, 0.33, 1]}
        - {type: capsule, size: [0.008, 0.02], pos: [0.066, 0.027, 0.009], euler: [0, 1.5708, 0], rgba: [0.66, 0.47, 0.33, 1]}
        - {type: capsule, size: [0.0095, 0.022], pos: [0.018, -0.057, 0.0095], euler: [1.5708, -0.7, 0], rgba: [0.66, 0.47, 0.33, 1]}
        - {type: box, size: [0.018, 0.033, 0.009], pos: [-0.062, 0, 0.009], rgba: [0.62, 0.44, 0.31, 1]}
        - {type: capsule, size: [0.021, 0.032], pos: [-0.14, 0, 0.021], euler: [0, 1.5708, 0], rgba: [0.62, 0.44, 0.31, 1]}
        - {type: capsule, size: [0.024, 0.012], pos: [-0.19, 0, 0.024], euler: [0, 1.5708, 0], rgba: [0.25, 0.45, 0.30, 1]}
    - geoms:  # 4: light olive tone, right hand, rounded palm, fingers spread
        - {type: box, size: [0.045, 0.041, 0.011], pos: [0, 0, 0.011], rgba: [0.85, 0.66, 0.50, 1]}
        - {type: ellipsoid, size: [0.051, 0.046, 0.0105], pos: [0, 0, 0.0105], rgba: [0.85, 0.66, 0.50, 1]}
        - {type: capsule, size: [0.0085, 0.023], pos: [0.07, 0.034, 0.0095], euler: [0, 1.5708, 0.25], rgba: [0.85, 0.66, 0.50, 1]}
        - {type: capsule, size: [0.009, 0.028], pos: [0.077, 0.012, 0.0095], euler: [0, 1.5708, 0.08], rgba: [0.85, 0.66, 0.50, 1]}
        - {type: capsule, size: [0.009, 0.026], pos: [0.076, -0.01, 0.0095], euler: [0, 1.5708, -0.08], rgba: [0.85, 0.66, 0.50, 1]}
        - {type: capsule, size: [0.008, 0.02], pos: [0.066, -0.032, 0.009], euler: [0, 1.5708, -0.25], rgba: [0.85, 0.66, 0.50, 1]}
        - {type: capsule, size: [0.0095, 0.023], pos: [0.02, 0.06, 0.0095], euler: [1.5708, 0.7, 0], rgba: [0.85, 0.66, 0.50, 1]}
        - {type: box, size: [0.016, 0.034, 0.0095], pos: [-0.06, 0, 0.0095], rgba: [0.80, 0.61, 0.46, 1]}

pencil_box_big:
  description: big open pencil box
  movable: false
  container: {half: [0.122, 0.042], floor: 0.004, rim: 0.05}
  yaw: [-0.5, 0.5]
  geoms:
    - {type: box, size: [0.13, 0.05, 0.002], pos: [0, 0, 0.002], rgba: [0.20, 0.35, 0.82, 1]}
    - {type: box, size: [0.13, 0.004, 0.025], pos: [0, 0.046, 0.025], rgba: [0.20, 0.35, 0.82, 1]}
    - {type: box, size: [0.13, 0.004, 0.025], pos: [0, -0.046, 0.025], rgba: [0.20, 0.35, 0.82, 1]}
    - {type: box, size: [0.004, 0.042, 0.025], pos: [0.126, 0, 0.025], rgba: [0.20, 0.35, 0.82, 1]}
    - {type: box, size: [0.004, 0.042, 0.025], pos: [-0.126, 0, 0.025], rgba: [0.20, 0.35, 0.82, 1]}

plate:
  description: grey plate
  movable: false
  surface: {center: [0, 0], half: [0.075, 0.075], top: 0.012}
  yaw: [-3.14, 3.14]
  geoms:
    - {type: cylinder, size: [0.11, 0.004], pos: [0, 0, 0.008], rgba: [0.58, 0.58, 0.60, 1]}
    - {type: cylinder, size: [0.08, 0.004], pos: [0, 0, 0.004], rgba: [0.52, 0.52, 0.54, 1]}

storage_box:
  description: transparent storage box
  movable: false
  container: {half: [0.085, 0.06], floor: 0.004, rim: 0.08}
  yaw: [-0.5, 0.5]
  geoms:
    - {type: box, size: [0.09, 0.065, 0.002], pos: [0, 0, 0.002], rgba: [0.80, 0.90, 1.0, 0.3]}
    - {type: box, size: [0.09, 0.0025, 0.04], pos: [0, 0.0625, 0.04], rgba: [0.80, 0.90, 1.0, 0.3]}
    - {type: box, size: [0.09, 0.0025, 0.04], pos: [0, -0.0625, 0.04], rgba: [0.80, 0.90, 1.0, 0.3]}
    - {type: box, size: [0.0025, 0.06, 0.04], pos: [0.0875, 0, 0.04], rgba: [0.80, 0.90, 1.0, 0.3]}
    - {type: box, size: [0.0025, 0.06, 0.04], pos: [-0.0875, 0, 0.04], rgba: [0.80, 0.90, 1.0, 0.3]}

real_hand:
  description: a person's hand resting on the table, forearm behind it
  kind: hand
  movable: false
  surface: {center: [0.0, 0], half: [0.05, 0.042], top: 0.022}
  yaw: [2.6, 3.7]
  geoms:
    - {type: box, size: [0.047, 0.042, 0.011], pos: [0, 0, 0.011], rgba: [0.55, 0.37, 0.26, 1]}
    - {type: ellipsoid, size: [0.052, 0.047, 0.0105], pos: [0, 0, 0.0105], rgba: [0.55, 0.37, 0.26, 1]}
    - {type: capsule, size: [0.0085, 0.022], pos: [0.07, 0.034, 0.009], euler: [0, 1.5708, 0.25], rgba: [0.55, 0.37, 0.26, 1]}
    - {type: capsule, size: [0.009, 0.027], pos: [0.078, 0.012, 0.009], euler: [0, 1.5708, 0.08], rgba: [0.55, 0.37, 0.26, 1]}
    - {type: capsule, size: [0.009, 0.025], pos: [0.076, -0.01, 0.009], euler: [0, 1.5708, -0.08], rgba: [0.55, 0.37, 0.26, 1]}
    - {type: capsule, size: [0.008, 0.019], pos: [0.066, -0.032, 0.009], euler: [0, 1.5708, -0.25], rgba: [0.55, 0.37, 0.26, 1]}
    - {type: capsule, size: [0.0095, 0.024], pos: [0.012, -0.062, 0.0095], euler: [1.5708, -0.7, 0], rgba: [0.55, 0.37, 0.26, 1]}
    - {type: box, size: [0.02, 0.032, 0.009], pos: [-0.065, 0, 0.009], rgba: [0.52, 0.35, 0.24, 1]}
    - {type: capsule, size: [0.022, 0.03], pos: [-0.142, 0, 0.022], euler: [0, 1.5708, 0], rgba: [0.50, 0.33, 0.23, 1]}
    - {type: capsule, size: [0.025, 0.01], pos: [-0.19, 0, 0.025], euler: [0, 1.5708, 0], rgba: [0.25, 0.30, 0.45, 1]}

moving_hand:
  description: a person's hand that moves once
  like: real_hand
  moving: true

# Grounding objects (grounding: true). They stand for what a pretrained VLM already knows
# about common kinds of tabletop places before it sees this robot's data: eleven kinds of
# surfaces and containers a household table holds (plates, dishes, mats, coasters, tiles,
# trays, books, notebooks, cake stands, storage boxes, crates), two or more looks each.
# The object_poses localizer's grounding scenes put a training target on or into them
# (sim.tasks.grounding_task; docs/training.md, "Finding objects of a kind"). The kinds and
# shapes were written from that list, not from an evaluated object: no look is a near-copy
# of an evaluated destination or hand of any suite, dev or test (tests/sim/test_splits.py,
# the near-copy check of sim.novelty), no test kind is among them, and no task of
# tasks.yaml uses them (recordings do not list them: catalog_names).
plate_white:
  kind: plate
  grounding: true
  description: white plate
  movable: false
  surface: {center: [0, 0], half: [0.065, 0.065], top: 0.012}
  yaw: [-3.14, 3.14]
  geoms:
    - {type: cylinder, size: [0.095, 0.003], pos: [0, 0, 0.009], rgba: [0.92, 0.92, 0.9, 1]}
    - {type: cylinder, size: [0.045, 0.003], pos: [0, 0, 0.003], rgba: [0.8, 0.8, 0.78, 1]}

plate_blue:
  kind: plate
  like: plate_white
  description: blue plate
  geoms:
    - {type: cylinder, size: [0.095, 0.003], pos: [0, 0, 0.009], rgba: [0.22, 0.38, 0.8, 1]}
    - {type: cylinder, size: [0.045, 0.003], pos: [0, 0, 0.003], rgba: [0.18, 0.3, 0.66, 1]}

plate_yellow:
  kind: plate
  like: plate_white
  description: yellow plate
  geoms:
    - {type: cylinder, size: [0.095, 0.003], pos: [0, 0, 0.009], rgba: [0.92, 0.8, 0.18, 1]}
    - {type: cylinder, size: [0.045, 0.003], pos: [0, 0, 0.003], rgba: [0.78, 0.68, 0.15, 1]}

dish_red:
  kind: dish
  grounding: true
  description: red square dish
  movable: false
  surface: {center: [0, 0], half: [0.06, 0.06], top: 0.012}
  yaw: [-0.8, 0.8]
  geoms:
    - {type: box, size: [0.08, 0.08, 0.003], pos: [0, 0, 0.009], rgba: [0.8, 0.18, 0.16, 1]}
    - {type: box, size: [0.05, 0.05, 0.003], pos: [0, 0, 0.003], rgba: [0.68, 0.15, 0.13, 1]}

dish_black:
  kind: dish
  like: dish_red
  description: black square dish
  geoms:
    - {type: box, size: [0.08, 0.08, 0.003], pos: [0, 0, 0.009], rgba: [0.12, 0.12, 0.13, 1]}
    - {type: box, size: [0.05, 0.05, 0.003], pos: [0, 0, 0.003], rgba: [0.2, 0.2, 0.21, 1]}

mat_grey:
  kind: mat
  grounding: true
  description: grey mat
  movable: false
  surface: {center: [0, 0], half: [0.07, 0.05], top: 0.004}
  yaw: [-0.5, 0.5]
  geoms:
    - {type: box, size: [0.08, 0.06, 0.002], pos: [0, 0, 0.002], rgba: [0.55, 0.55, 0.57, 1]}

mat_purple:
  kind: mat
  like: mat_grey
  description: purple mat
  geoms:
    - {type: box, size: [0.08, 0.06, 0.002], pos: [0, 0, 0.002], rgba: [0.5, 0.28, 0.65, 1]}

mat_orange:
  kind: mat
  like: mat_grey
  description: orange mat
  geoms:
    - {type: box, size: [0.08, 0.06, 0.002], pos: [0, 0, 0.002], rgba: [0.92, 0.5, 0.12, 1]}

coaster_green:
  kind: coaster
  grounding: true
  description: green coaster
  movable: false
  surface: {center: [0, 0], half: [0.035, 0.035], top: 0.006}
  yaw: [-3.14, 3.14]
  geoms:
    - {type: cylinder, size: [0.05, 0.003], pos: [0, 0, 0.003], rgba: [0.22, 0.62, 0.28, 1]}

coaster_brown:
  kind: coaster
  like: coaster_green
  description: brown coaster
  geoms:
    - {type: cylinder, size: [0.05, 0.003], pos: [0, 0, 0.003], rgba: [0.5, 0.33, 0.2, 1]}

tile_white:
  kind: tile
  grounding: true
  description: white tile
  movable: false
  surface: {center: [0, 0], half: [0.04, 0.04], top: 0.008}
  yaw: [-0.8, 0.8]
  geoms:
    - {type: box, size: [0.05, 0.05, 0.004], pos: [0, 0, 0.004], rgba: [0.9, 0.88, 0.84, 1]}

tile_blue:
  kind: tile
  like: tile_white
  description: blue tile
  geoms:
    - {type: box, size: [0.05, 0.05, 0.004], pos: [0, 0, 0.004], rgba: [0.16, 0.3, 0.62, 1]}

tray_black:
  kind: tray
  grounding: true
  description: black tray
  movable: false
  container: {floor: 0.006, half: [0.11, 0.07], rim: 0.02}
  yaw: [-0.5, 0.5]
  geoms:
    - {type: box, size: [0.12, 0.08, 0.003], pos: [0, 0, 0.003], rgba: [0.12, 0.12, 0.13, 1]}
    - {type: box, size: [0.12, 0.003, 0.008], pos: [0, 0.077, 0.012], rgba: [0.12, 0.12, 0.13, 1]}
    - {type: box, size: [0.12, 0.003, 0.008], pos: [0, -0.077, 0.012], rgba: [0.12, 0.12, 0.13, 1]}
    - {type: box, size: [0.003, 0.074, 0.008], pos: [0.117, 0, 0.012], rgba: [0.12, 0.12, 0.13, 1]}
    - {type: box, size: [0.003, 0.074, 0.008], pos: [-0.117, 0, 0.012], rgba: [0.12, 0.12, 0.13, 1]}

tray_silver:
  kind: tray
  like: tray_black
  description: silver tray
  geoms:
    - {type: box, size: [0.12, 0.08, 0.003], pos: [0, 0, 0.003], rgba: [0.75, 0.76, 0.78, 1]}
    - {type: box, size: [0.12, 0.003, 0.008], pos: [0, 0.077, 0.012], rgba: [0.75, 0.76, 0.78, 1]}
    - {type: box, size: [0.12, 0.003, 0.008], pos: [0, -0.077, 0.012], rgba: [0.75, 0.76, 0.78, 1]}
    - {type: box, size: [0.003, 0.074, 0.008], pos: [0.117, 0, 0.012], rgba: [0.75, 0.76, 0.78, 1]}
    - {type: box, size: [0.003, 0.074, 0.008], pos: [-0.117, 0, 0.012], rgba: [0.75, 0.76, 0.78, 1]}

book_red:
  kind: book
  grounding: true
  description: red book
  movable: false
  surface: {center: [0, 0], half: [0.06, 0.045], top: 0.024}
  yaw: [-0.5, 0.5]
  geoms:
    - {type: box, size: [0.075, 0.055, 0.012], pos: [0, 0, 0.012], rgba: [0.96, 0.94, 0.86, 1]}
    - {type: box, size: [0.077, 0.057, 0.0015], pos: [0, 0, 0.0225], rgba: [0.72, 0.14, 0.16, 1]}
    - {type: box, size: [0.004, 0.057, 0.012], pos: [-0.077, 0, 0.012], rgba: [0.72, 0.14, 0.16, 1]}

book_green:
  kind: book
  like: book_red
  description: green book
  geoms:
    - {type: box, size: [0.075, 0.055, 0.012], pos: [0, 0, 0.012], rgba: [0.96, 0.94, 0.86, 1]}
    - {type: box, size: [0.077, 0.057, 0.0015], pos: [0, 0, 0.0225], rgba: [0.14, 0.46, 0.26, 1]}
    - {type: box, size: [0.004, 0.057, 0.012], pos: [-0.077, 0, 0.012], rgba: [0.14, 0.46, 0.26, 1]}

notebook_yellow:
  kind: notebook
  grounding: true
  description: yellow notebook
  movable: false
  surface: {center: [0, 0], half: [0.055, 0.04], top: 0.008}
  yaw: [-0.5, 0.5]
  geoms:
    - {type: box, size: [0.07, 0.05, 0.004], pos: [0, 0, 0.004], rgba: [0.95, 0.82, 0.2, 1]}
    - {type: capsule, size: [0.005, 0.05], pos: [-0.072, 0, 0.005], euler: [1.5708, 0, 0], rgba: [0.6, 0.6, 0.62, 1]}

notebook_purple:
  kind: notebook
  like: notebook_yellow
  description: purple notebook
  geoms:
    - {type: box, size: [0.07, 0.05, 0.004], pos: [0, 0, 0.004], rgba: [0.45, 0.25, 0.6, 1]}
    - {type: capsule, size: [0.005, 0.05], pos: [-0.072, 0, 0.005], euler: [1.5708, 0, 0], rgba: [0.6, 0.6, 0.62, 1]}

cake_stand_white:
  kind: cake_stand
  grounding: true
  description: white cake stand
  movable: false
  surface: {center: [0, 0], half: [0.055, 0.055], top: 0.046}
  yaw: [-3.14, 3.14]
  geoms:
    - {type: cylinder, size: [0.08, 0.003], pos: [0, 0, 0.043], rgba: [0.92, 0.92, 0.9, 1]}
    - {type: cylinder, size: [0.012, 0.02], pos: [0, 0, 0.02], rgba: [0.85, 0.85, 0.83, 1]}
    - {type: cylinder, size: [0.045, 0.003], pos: [0, 0, 0.003], rgba: [0.85, 0.85, 0.83, 1]}

cake_stand_pink:
  kind: cake_stand
  like: cake_stand_white
  description: pink cake stand
  geoms:
    - {type: cylinder, size: [0.08, 0.003], pos: [0, 0, 0.043], rgba: [0.92, 0.6, 0.7, 1]}
    - {type: cylinder, size: [0.012, 0.02], pos: [0, 0, 0.02], rgba: [0.85, 0.52, 0.62, 1]}
    - {type: cylinder, size: [0.045, 0.003], pos: [0, 0, 0.003], rgba: [0.85, 0.52, 0.62, 1]}

storage_box_green:
  kind: storage_box
  grounding: true
  description: green storage box
  movable: false
  container: {floor: 0.004, half: [0.07, 0.07], rim: 0.05}
  yaw: [-0.8, 0.8]
  geoms:
    - {type: box, size: [0.075, 0.075, 0.002], pos: [0, 0, 0.002], rgba: [0.22, 0.62, 0.28, 1]}
    - {type: box, size: [0.075, 0.0025, 0.025], pos: [0, 0.0725, 0.025], rgba: [0.22, 0.62, 0.28, 1]}
    - {type: box, size: [0.075, 0.0025, 0.025], pos: [0, -0.0725, 0.025], rgba: [0.22, 0.62, 0.28, 1]}
    - {type: box, size: [0.0025, 0.07, 0.025], pos: [0.0725, 0, 0.025], rgba: [0.22, 0.62, 0.28, 1]}
    - {type: box, size: [0.0025, 0.07, 0.025], pos: [-0.0725, 0, 0.025], rgba: [0.22, 0.62, 0.28, 1]}

storage_box_white:
  kind: storage_box
  like: storage_box_green
  description: white storage box
  geoms:
    - {type: box, size: [0.075, 0.075, 0.002], pos: [0, 0, 0.002], rgba: [0.93, 0.93, 0.92, 1]}
    - {type: box, size: [0.075, 0.0025, 0.025], pos: [0, 0.0725, 0.025], rgba: [0.93, 0.93, 0.92, 1]}
    - {type: box, size: [0.075, 0.0025, 0.025], pos: [0, -0.0725, 0.025], rgba: [0.93, 0.93, 0.92, 1]}
    - {type: box, size: [0.0025, 0.07, 0.025], pos: [0.0725, 0, 0.025], rgba: [0.93, 0.93, 0.92, 1]}
    - {type: box, size: [0.0025, 0.07, 0.025], pos: [-0.0725, 0, 0.025], rgba: [0.93, 0.93, 0.92, 1]}

crate_brown:
  kind: crate
  grounding: true
  description: brown crate
  movable: false
  container: {floor: 0.006, half: [0.075, 0.055], rim: 0.044}
  yaw: [-0.5, 0.5]
  geoms:
    - {type: box, size: [0.08, 0.06, 0.003], pos: [0, 0, 0.003], rgba: [0.6, 0.42, 0.25, 1]}
    - {type: box, size: [0.08, 0.003, 0.006], pos: [0, 0.058, 0.014], rgba: [0.6, 0.42, 0.25, 1]}
    - {type: box, size: [0.08, 0.003, 0.006], pos: [0, 0.058, 0.036], rgba: [0.6, 0.42, 0.25, 1]}
    - {type: box, size: [0.08, 0.003, 0.006], pos: [0, -0.058, 0.014], rgba: [0.6, 0.42, 0.25, 1]}
    - {type: box, size: [0.08, 0.003, 0.006], pos: [0, -0.058, 0.036], rgba: [0.6, 0.42, 0.25, 1]}
    - {type: box, size: [0.003, 0.055, 0.02], pos: [0.078, 0, 0.022], rgba: [0.6, 0.42, 0.25, 1]}
    - {type: box, size: [0.003, 0.055, 0.02], pos: [-0.078, 0, 0.022], rgba: [0.6, 0.42, 0.25, 1]}

crate_grey:
  kind: crate
  like: crate_brown
  description: grey crate
  geoms:
    - {type: box, size: [0.08, 0.06, 0.003], pos: [0, 0, 0.003], rgba: [0.5, 0.5, 0.52, 1]}
    - {type: box, size: [0.08, 0.003, 0.006], pos: [0, 0.058, 0.014], rgba: [0.5, 0.5, 0.52, 1]}
    - {type: box, size: [0.08, 0.003, 0.006], pos: [0, 0.058, 0.036], rgba: [0.5, 0.5, 0.52, 1]}
    - {type: box, size: [0.08, 0.003, 0.006], pos: [0, -0.058, 0.014], rgba: [0.5, 0.5, 0.52, 1]}
    - {type: box, size: [0.08, 0.003, 0.006], pos: [0, -0.058, 0.036], rgba: [0.5, 0.5, 0.52, 1]}
    - {type: box, size: [0.003, 0.055, 0.02], pos: [0.078, 0, 0.022], rgba: [0.5, 0.5, 0.52, 1]}
    - {type: box, size: [0.003, 0.055, 0.02], pos: [-0.078, 0, 0.022], rgba: [0.5, 0.5, 0.52, 1]}

# ---- the frozen test split (docs/evaluation.md): the destinations and hands of the
# `*-test` suites. Written once, in one commit, before any run on them. `split: test`
# keeps them out of every recording's object vocabulary and of the grounding scenes; each
# shares no geometry with any other entry (tests/sim/test_splits.py: the near-copy check of
# sim.novelty), and no colour with the training and grounding objects.

fruit_bowl:
  description: round teal bowl
  split: test
  movable: false
  container: {half: [0.046, 0.046], floor: 0.006, rim: 0.047}
  yaw: [-3.14, 3.14]
  geoms:
    - {type: cylinder, size: [0.062, 0.003], pos: [0, 0, 0.003], rgba: [0.0, 0.44, 0.46, 1]}
    - {type: box, size: [0.004, 0.0195, 0.022], pos: [0.07, 0.0, 0.025], euler: [0.0, 0.0, 0.0], rgba: [0.0, 0.5, 0.52, 1]}
    - {type: box, size: [0.004, 0.0195, 0.022], pos: [0.0606, 0.035, 0.025], euler: [0.0, 0.0, 0.5236], rgba: [0.0, 0.5, 0.52, 1]}
    - {type: box, size: [0.004, 0.0195, 0.022], pos: [0.035, 0.0606, 0.025], euler: [0.0, 0.0, 1.0472], rgba: [0.0, 0.5, 0.52, 1]}
    - {type: box, size: [0.004, 0.0195, 0.022], pos: [0.0, 0.07, 0.025], euler: [0.0, 0.0, 1.5708], rgba: [0.0, 0.5, 0.52, 1]}
    - {type: box, size: [0.004, 0.0195, 0.022], pos: [-0.035, 0.0606, 0.025], euler: [0.0, 0.0, 2.0944], rgba: [0.0, 0.5, 0.52, 1]}
    - {type: box, size: [0.004, 0.0195, 0.022], pos: [-0.0606, 0.035, 0.025], euler: [0.0, 0.0, 2.618], rgba: [0.0, 0.5, 0.52, 1]}
    - {type: box, size: [0.004, 0.0195, 0.022], pos: [-0.07, 0.0, 0.025], euler: [0.0, 0.0, 3.1416], rgba: [0.0, 0.5, 0.52, 1]}
    - {type: box, size: [0.004, 0.0195, 0.022], pos: [-0.0606, -0.035, 0.025], euler: [0.0, 0.0, 3.6652], rgba: [0.0, 0.5, 0.52, 1]}
    - {type: box, size: [0.004, 0.0195, 0.022], pos: [-0.035, -0.0606, 0.025], euler: [0.0, 0.0, 4.1888], rgba: [0.0, 0.5, 0.52, 1]}
    - {type: box, size: [0.004, 0.0195, 0.022], pos: [-0.0, -0.07, 0.025], euler: [0.0, 0.0, 4.7124], rgba: [0.0, 0.5, 0.52, 1]}
    - {type: box, size: [0.004, 0.0195, 0.022], pos: [0.035, -0.0606, 0.025], euler: [0.0, 0.0, 5.236], rgba: [0.0, 0.5, 0.52, 1]}
    - {type: box, size: [0.004, 0.0195, 0.022], pos: [0.0606, -0.035, 0.025], euler: [0.0, 0.0, 5.7596], rgba: [0.0, 0.5, 0.52, 1]}

cutting_board:
  description: pink cutting board with a handle
  split: test
  movable: false
  surface: {center: [0, 0], half: [0.085, 0.05], top: 0.014}
  yaw: [-0.6, 0.6]
  geoms:
    - {type: box, size: [0.1, 0.065, 0.007], pos: [0, 0, 0.007], rgba: [0.93, 0.45, 0.62, 1]}
    - {type: box, size: [0.03, 0.028, 0.006], pos: [0.128, 0, 0.006], rgba: [0.93, 0.45, 0.62, 1]}
    - {type: cylinder, size: [0.009, 0.0005], pos: [0.138, 0, 0.0125], rgba: [0.35, 0.15, 0.22, 1]}
    - {type: box, size: [0.09, 0.002, 0.0005], pos: [0, 0.055, 0.0142], rgba: [0.97, 0.62, 0.74, 1]}
    - {type: box, size: [0.09, 0.002, 0.0005], pos: [0, -0.055, 0.0142], rgba: [0.97, 0.62, 0.74, 1]}
    - {type: box, size: [0.002, 0.055, 0.0005], pos: [0.09, 0, 0.0142], rgba: [0.97, 0.62, 0.74, 1]}
    - {type: box, size: [0.002, 0.055, 0.0005], pos: [-0.09, 0, 0.0142], rgba: [0.97, 0.62, 0.74, 1]}

wire_basket:
  description: olive wire basket
  split: test
  movable: false
  container: {half: [0.088, 0.05], floor: 0.004, rim: 0.06}
  yaw: [-0.5, 0.5]
  geoms:
    - {type: box, size: [0.1, 0.062, 0.002], pos: [0, 0, 0.002], rgba: [0.42, 0.44, 0.13, 1]}
    - {type: capsule, size: [0.0045, 0.027], pos: [-0.1, -0.062, 0.031], rgba: [0.5, 0.52, 0.16, 1]}
    - {type: capsule, size: [0.0045, 0.027], pos: [-0.1, 0.062, 0.031], rgba: [0.5, 0.52, 0.16, 1]}
    - {type: capsule, size: [0.0045, 0.027], pos: [0.1, -0.062, 0.031], rgba: [0.5, 0.52, 0.16, 1]}
    - {type: capsule, size: [0.0045, 0.027], pos: [0.1, 0.062, 0.031], rgba: [0.5, 0.52, 0.16, 1]}
    - {type: capsule, size: [0.004, 0.1], pos: [0, -0.062, 0.014], euler: [0, 1.5708, 0], rgba: [0.5, 0.52, 0.16, 1]}
    - {type: capsule, size: [0.004, 0.1], pos: [0, 0.062, 0.014], euler: [0, 1.5708, 0], rgba: [0.5, 0.52, 0.16, 1]}
    - {type: capsule, size: [0.004, 0.062], pos: [-0.1, 0, 0.014], euler: [1.5708, 0, 0], rgba: [0.5, 0.52, 0.16, 1]}
    - {type: capsule, size: [0.004, 0.062], pos: [0.1, 0, 0.014], euler: [1.5708, 0, 0], rgba: [0.5, 0.52, 0.16, 1]}
    - {type: capsule, size: [0.004, 0.1], pos: [0, -0.062, 0.036], euler: [0, 1.5708, 0], rgba: [0.5, 0.52, 0.16, 1]}
    - {type: capsule, size: [0.004, 0.1], pos: [0, 0.062, 0.036], euler: [0, 1.5708, 0], rgba: [0.5, 0.52, 0.16, 1]}
    - {type: capsule, size: [0.004, 0.062], pos: [-0.1, 0, 0.036], euler: [1.5708, 0, 0], rgba: [0.5, 0.52, 0.16, 1]}
    - {type: capsule, size: [0.004, 0.062], pos: [0.1, 0, 0.036], euler: [1.5708, 0, 0], rgba: [0.5, 0.52, 0.16, 1]}
    - {type: capsule, size: [0.004, 0.1], pos: [0, -0.062, 0.058], euler: [0, 1.5708, 0], rgba: [0.5, 0.52, 0.16, 1]}
    - {type: capsule, size: [0.004, 0.1], pos: [0, 0.062, 0.058], euler: [0, 1.5708, 0], rgba: [0.5, 0.52, 0.16, 1]}
    - {type: capsule, size: [0.004, 0.062], pos: [-0.1, 0, 0.058], euler: [1.5708, 0, 0], rgba: [0.5, 0.52, 0.16, 1]}
    - {type: capsule, size: [0.004, 0.062], pos: [0.1, 0, 0.058], euler: [1.5708, 0, 0], rgba: [0.5, 0.52, 0.16, 1]}

hand_wide:
  description: a person's large open hand, fingers spread, teal sleeve
  kind: hand
  split: test
  movable: false
  surface: {center: [-0.0027, 0.0168], half: [0.037, 0.037], top: 0.0255}
  yaw: [2.55, 3.75]
  geoms:
    - {type: box, size: [0.0534, 0.0499, 0.0128], pos: [-0.0027, 0.0168, 0.0128], euler: [0.0, 0.0, 0.32], rgba: [0.98, 0.83, 0.77, 1]}
    - {type: capsule, size: [0.0102, 0.0278], pos: [0.057, 0.0947, 0.0102], euler: [0.0, 1.5708, 0.77], rgba: [0.98, 0.83, 0.77, 1]}
    - {type: capsule, size: [0.0107, 0.0336], pos: [0.0757, 0.0652, 0.0107], euler: [0.0, 1.5708, 0.49], rgba: [0.98, 0.83, 0.77, 1]}
    - {type: capsule, size: [0.0107, 0.0313], pos: [0.0858, 0.0283, 0.0107], euler: [0.0, 1.5708, 0.2], rgba: [0.98, 0.83, 0.77, 1]}
    - {type: capsule, size: [0.0095, 0.0244], pos: [0.0871, -0.0055, 0.0095], euler: [0.0, 1.5708, -0.1], rgba: [0.98, 0.83, 0.77, 1]}
    - {type: capsule, size: [0.011, 0.0255], pos: [-0.0241, 0.1028, 0.011], euler: [0.0, 1.5708, 1.37], rgba: [0.98, 0.83, 0.77, 1]}
    - {type: capsule, size: [0.0244, 0.04], pos: [-0.108, 0.0, 0.0244], euler: [0, 1.5708, 0], rgba: [0.98, 0.83, 0.77, 1]}
    - {type: capsule, size: [0.0292, 0.045], pos: [-0.1784, 0.0, 0.0292], euler: [0, 1.5708, 0], rgba: [0.05, 0.48, 0.5, 1]}

hand_small:
  description: a person's small hand with slightly curled fingers, wrist bent, burgundy sleeve
  kind: hand
  split: test
  movable: false
  surface: {center: [-0.0156, -0.0113], half: [0.028, 0.028], top: 0.0172}
  yaw: [2.55, 3.75]
  geoms:
    - {type: ellipsoid, size: [0.041, 0.0377, 0.0086], pos: [-0.0156, -0.0113, 0.0086], euler: [0.0, 0.0, -0.28], rgba: [0.26, 0.16, 0.11, 1]}
    - {type: capsule, size: [0.007, 0.018], pos: [0.0505, -0.001, 0.0102], euler: [0.0, 1.3908, -0.18], rgba: [0.26, 0.16, 0.11, 1]}
    - {type: capsule, size: [0.0074, 0.0213], pos: [0.0487, -0.0197, 0.0112], euler: [0.0, 1.3908, -0.25], rgba: [0.26, 0.16, 0.11, 1]}
    - {type: capsule, size: [0.0074, 0.0205], pos: [0.0428, -0.0374, 0.0111], euler: [0.0, 1.3908, -0.31], rgba: [0.26, 0.16, 0.11, 1]}
    - {type: capsule, size: [0.0066, 0.0156], pos: [0.033, -0.0527, 0.0093], euler: [0.0, 1.3908, -0.38], rgba: [0.26, 0.16, 0.11, 1]}
    - {type: capsule, size: [0.0078, 0.0172], pos: [-0.0245, -0.0766, 0.0078], euler: [0.0, 1.5708, -1.13], rgba: [0.26, 0.16, 0.11, 1]}
    - {type: capsule, size: [0.0172, 0.05], pos: [-0.1153, 0.0, 0.0172], euler: [0, 1.5708, 0], rgba: [0.26, 0.16, 0.11, 1]}
    - {type: capsule, size: [0.0207, 0.045], pos: [-0.2, 0.0, 0.0207], euler: [0, 1.5708, 0], rgba: [0.5, 0.1, 0.2, 1]}

hand_gloved:
  description: a person's hand in a light-blue glove, fingers together, white cuff
  kind: hand
  split: test
  movable: false
  surface: {center: [0.0088, -0.0076], half: [0.03, 0.03], top: 0.024}
  yaw: [2.55, 3.75]
  geoms:
    - {type: box, size: [0.05, 0.04, 0.012], pos: [0.0088, -0.0076, 0.012], euler: [0.0, 0.0, -0.36], rgba: [0.45, 0.7, 0.92, 1]}
    - {type: capsule, size: [0.0095, 0.025], pos: [0.0912, -0.0098, 0.0095], euler: [0.0, 1.5708, -0.36], rgba: [0.45, 0.7, 0.92, 1]}
    - {type: capsule, size: [0.0095, 0.03], pos: [0.0895, -0.0284, 0.0095], euler: [0.0, 1.5708, -0.36], rgba: [0.45, 0.7, 0.92, 1]}
    - {type: capsule, size: [0.0095, 0.028], pos: [0.0813, -0.0445, 0.0095], euler: [0.0, 1.5708, -0.36], rgba: [0.45, 0.7, 0.92, 1]}
    - {type: capsule, size: [0.009, 0.023], pos: [0.0701, -0.0596, 0.009], euler: [0.0, 1.5708, -0.36], rgba: [0.45, 0.7, 0.92, 1]}
    - {type: capsule, size: [0.0105, 0.022], pos: [0.0478, 0.0377, 0.0105], euler: [0.0, 1.5708, -0.01], rgba: [0.45, 0.7, 0.92, 1]}
    - {type: capsule, size: [0.021, 0.035], pos: [-0.0856, 0.01, 0.021], euler: [0, 1.5708, 0], rgba: [0.45, 0.7, 0.92, 1]}
    - {type: capsule, size: [0.0252, 0.045], pos: [-0.153, 0.01, 0.0252], euler: [0, 1.5708, 0], rgba: [0.95, 0.95, 0.93, 1]}
    - {type: cylinder, size: [0.0242, 0.006], pos: [-0.05, 0.01, 0.021], euler: [0, 1.5708, 0], rgba: [0.3, 0.52, 0.8, 1]}

moving_hand_wide:
  like: hand_wide
  moving: [reach, carry]  # moves before the grasp and again while the object is carried

moving_hand_small:
  like: hand_small
  moving: [reach, carry]  # moves before the grasp and again while the object is carried

moving_hand_gloved:
  like: hand_gloved
  moving: [reach, carry]  # moves before the grasp and again while the object is carried
