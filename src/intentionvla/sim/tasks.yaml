# IntentionSim task registry (data, not code). Each task names the object to pick
# (target), where it goes (placement, relation on|in), the pool of distractors (3 are
# drawn per episode), a time limit in control steps (10 Hz), and its instructions:
#   direct     the explicit command
#   intention  the training pool of intention instructions (recorded for training)
#   unseen     held-out intention instructions: never recorded, only evaluated
# Training data is in-distribution only (like the paper): the `train` suite is the
# in-distribution tasks with their direct and training intention instructions. Novel-
# object and HRI tasks never appear in training data.
tasks:
  phone_on_hand:
    group: in_distribution
    target: phone
    placement: hand
    relation: "on"
    distractors: [charger, glue_stick, marker, rag, pencil_box]
    time_limit: 160
    direct: "Put the phone on the hand."
    intention:
      - "I want to call my friend."
      - "Could you pass me my phone?"
      - "I need to check my messages."
      - "I'd like to make a quick call."
      - "I want to text my mom."
      - "Let me see what time my meeting starts on my calendar."
      - "I have to answer an email on my mobile."
      - "I'm waiting for an important call, hand me the device I'd take it on."
      - "I want to take a picture of this."
      - "I need to look up the address of the restaurant."
      - "Can I have the thing I use to scroll social media?"
      - "I'd like to order a taxi."
    unseen:
      - "I want to hear my sister's voice."
      - "My boss might have texted me, let me check."
      - "I'd like to video chat with my family."
      - "Let me set an alarm for tomorrow morning."
      - "I need to pay for lunch with my mobile wallet."

  gluestick_on_hand:
    group: in_distribution
    target: glue_stick
    placement: hand
    relation: "on"
    distractors: [phone, charger, marker, rag, pencil_box]
    time_limit: 160
    direct: "Put the glue stick on the hand."
    intention:
      - "I need to stick this photo into my notebook."
      - "I want to glue these two sheets of paper together."
      - "This label keeps falling off, I need something to fix it."
      - "I'm making a collage for my kid."
      - "I have to seal this envelope."
      - "The page of my book came loose."
      - "I want to paste this note onto the poster."
      - "Give me what I need to attach this paper cut-out."
      - "My craft project needs some adhesive."
      - "I need to stick the receipt onto my expense report."
      - "Help me fix the torn corner of this card."
    unseen:
      - "I want to put this ticket into my scrapbook."
      - "The wallpaper sample needs to stay on this sheet."
      - "I'm assembling a paper model and need to join the parts."
      - "This sticker lost its stickiness."
      - "I want to mount this drawing on cardboard."

  marker_on_hand:
    group: in_distribution
    target: marker
    placement: hand
    relation: "on"
    distractors: [phone, charger, glue_stick, rag, pencil_box]
    time_limit: 160
    direct: "Put the marker on the hand."
    intention:
      - "I want to write something on the whiteboard."
      - "I need to label this box."
      - "Let me highlight the important line."
      - "I want to draw a picture."
      - "I need to sign this package."
      - "I'd like to mark the date on the calendar."
      - "I have to write my name on my lunch bag."
      - "Let me circle the answer on this sheet."
      - "I need to note down a phone number quickly."
      - "I want to color in this sketch."
      - "Something to write with, please."
    unseen:
      - "I need to jot down a reminder."
      - "Let me sketch the plan for the room."
      - "I want to underline this sentence in red."
      - "I have to number these folders."
      - "I'd like to doodle while I think."

  phone_on_charger:
    group: in_distribution
    target: phone
    placement: charger
    relation: "on"
    distractors: [glue_stick, marker, rag, pencil_box]
    time_limit: 160
    direct: "Put the phone on the charger."
    intention:
      - "My phone is out of battery."
      - "My mobile is about to die."
      - "The battery icon on my phone is red."
      - "I'll need my phone fully charged for the trip tomorrow."
      - "My phone keeps warning me about low power."
      - "Please power up my phone."
      - "My phone only has five percent left."
      - "I forgot to charge my phone last night."
      - "The phone needs some juice."
      - "My phone will shut down soon."
      - "Let my phone recharge while I work."
    unseen:
      - "My mobile won't last until the evening."
      - "The phone just turned itself off."
      - "I'd like my phone topped up before the call."
      - "My device is running on fumes."
      - "Could you make sure my phone has power later?"

  rag_on_hand:
    group: in_distribution
    target: rag
    placement: hand
    relation: "on"
    distractors: [phone, charger, glue_stick, marker, pencil_box]
    time_limit: 160
    direct: "Put the rag on the hand."
    intention:
      - "I spilled my coffee on the desk."
      - "The table is dusty."
      - "I need to wipe my hands."
      - "There is water all over the counter."
      - "My screen is covered in fingerprints."
      - "I want to clean up this mess."
      - "Some juice dripped on the floor."
      - "My glasses are smudged."
      - "The whiteboard needs wiping."
      - "I have to dry this cup."
      - "Crumbs are everywhere."
    unseen:
      - "I knocked over a glass of milk."
      - "My shoes are muddy."
      - "The window sill is dirty."
      - "There is paint on my fingers."
      - "I want to polish the desk lamp."

  pencilbox_on_hand:
    group: in_distribution
    target: pencil_box
    placement: hand
    relation: "on"
    distractors: [phone, charger, glue_stick, marker, rag]
    time_limit: 160
    direct: "Put the pencil box on the hand."
    intention:
      - "I need a pencil for my homework."
      - "I want to sharpen my pencils."
      - "Where do I keep my eraser? I need it."
      - "I'm packing my school bag."
      - "I need a ruler to draw a straight line."
      - "Let me put my pens away."
      - "I want to find my compass for geometry class."
      - "I need my stationery for the exam."
      - "My pens are scattered, give me the case to keep them."
      - "I'm going to class now."
      - "Hand me the case with my drawing pencils."
    unseen:
      - "I have a maths test in ten minutes."
      - "I need a fresh lead refill."
      - "I want to tidy up my writing tools."
      - "My art class starts soon."
      - "Where is my sharpener kept?"

  marker_in_pencilbox_big:
    group: novel
    target: marker
    placement: pencil_box_big
    relation: "in"
    distractors: [phone, glue_stick, rag, charger]
    time_limit: 180
    direct: "Put the marker in the big pencil box."
    unseen:
      - "Make sure the writing instrument is properly stored in its case."

  rag_on_plate:
    group: novel
    target: rag
    placement: plate
    relation: "on"
    distractors: [phone, glue_stick, marker, charger]
    time_limit: 160
    direct: "Put the rag on the grey plate."
    unseen:
      - "I need to clean the dish."

  gluestick_in_storagebox:
    group: novel
    target: glue_stick
    placement: storage_box
    relation: "in"
    distractors: [phone, marker, rag, charger]
    time_limit: 180
    direct: "Put the glue stick in the transparent storage box."
    unseen:
      - "Return the adhesive tool to its storage box."

  phone_on_real_hand:
    group: hri
    target: phone
    placement: real_hand
    relation: "on"
    distractors: [charger, glue_stick, marker, rag, pencil_box]
    time_limit: 160
    direct: "Put the phone on the person's hand."
    intention:
      - "I want to call my friend."

  phone_on_moving_hand:
    group: hri
    target: phone
    placement: moving_hand
    relation: "on"
    distractors: [charger, glue_stick, marker, rag, pencil_box]
    time_limit: 200
    direct: "Put the phone on the person's hand."
    intention:
      - "I want to call my friend."

# Suites: which task groups (or task ids) and which instruction kinds. `all` is every
# evaluation suite together.
suites:
  id-direct: {groups: [in_distribution], kinds: [direct]}
  id-intention: {groups: [in_distribution], kinds: [intention]}
  unseen-instruction: {groups: [in_distribution], kinds: [unseen]}
  novel-object: {groups: [novel], kinds: [unseen]}
  hri-static: {tasks: [phone_on_real_hand], kinds: [intention]}
  hri-moving: {tasks: [phone_on_moving_hand], kinds: [intention]}
  train: {groups: [in_distribution], kinds: [direct, intention]}
  all: {suites: [id-direct, id-intention, unseen-instruction, novel-object, hri-static, hri-moving]}
