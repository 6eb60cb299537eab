# IntentionSim task registry (data, not code). Each task names the object to pick
# (target), where it goes (placement, relation on|in), the pool of distractors (3 are
# drawn per episode), a time limit in control steps (10 Hz), and its instructions:
#   direct     the explicit command
#   intention  the training pool of intention instructions (recorded for training)
#   unseen     held-out intention instructions: never recorded, only evaluated (dev split)
#   test       held-out instructions of the frozen test split: never recorded, never tuned on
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
    test:
      - "Where did I leave my phone? Could you bring it over to me?"
      - "Ugh, I can't reach my phone from here and it keeps buzzing."
      - "You know that rectangular gadget I use for calls and photos? Grab it and give it to me, I'm expecting a delivery driver to ring any minute now."
      - "Phone, please."
      - "You could help me out by getting me the thing that's ringing."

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
    test:
      - "Do you see the purple glue stick? Can I borrow it?"
      - "This poster corner won't stay on the wall, it's so annoying."
      - "My daughter's school project has a dozen paper flowers that still have to be fixed to the card, and I've run out of the sticky stuff in my drawer, so hand me what you've got."
      - "Glue, quick."
      - "You'd make my day if you passed me something to stick this coupon down with."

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
    test:
      - "Is that a marker over there? Would you pass it to me?"
      - "I can never find a pen when I need to write something down."
      - "The moving boxes all look the same and I have to write which room each one goes to before the truck arrives, so give me something thick to write with."
      - "Marker!"
      - "You could save me a trip by handing me something to write on this cardboard."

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
    test:
      - "Could you set my phone down somewhere it can charge?"
      - "Great, my phone died right in the middle of the call again."
      - "I'll be on the road all afternoon with the maps open, and the battery barely made it through the morning, so it really needs to fill up before I leave."
      - "Charge the phone."
      - "You should put my phone where it gets its power back."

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
    test:
      - "Can you hand me something to mop up this tea?"
      - "Oh no, the ink cartridge leaked all over my desk."
      - "The cat knocked the flower pot off the shelf and now there is wet soil spread across the counter, so I need something to wipe it up with before it dries."
      - "Cloth, please."
      - "You'd better give me the rag, my hands are covered in grease."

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
    test:
      - "Could you pass me the case where I keep my pens?"
      - "I can't find a single sharpened pencil anywhere in this room."
      - "I'm heading out to the library to study for the afternoon and I want to bring all my pens, pencils and the eraser together in one place, so give me the thing that holds them."
      - "Pencil case."
      - "You could help me pack by handing me my case of pencils."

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

  # ---- the frozen test split (docs/evaluation.md). Written once, in one commit, before
  # any run on it; nothing (training or grounding data, hyper-parameters, design choices)
  # is derived from these entries or chosen by their results. Their objects carry
  # `split: test` in objects.yaml and share no geometry with any other catalog entry.
  gluestick_in_fruit_bowl:
    group: novel_test
    target: glue_stick
    placement: fruit_bowl
    relation: "in"
    distractors: [phone, marker, rag, charger]
    time_limit: 180
    direct: "Put the glue stick in the teal bowl."
    test:
      - "Could you drop the glue stick into the round teal bowl?"
      - "The glue stick should go in that bowl, please."
      - "I keep losing my glue; can it live in the bowl from now on?"
      - "That sticky craft tube is cluttering the desk, tuck it into the bowl for me."
      - "You'd help me a lot by storing the thing I glue paper with inside the teal bowl."

  rag_on_cutting_board:
    group: novel_test
    target: rag
    placement: cutting_board
    relation: "on"
    distractors: [phone, glue_stick, marker, charger]
    time_limit: 160
    direct: "Put the rag on the pink cutting board."
    test:
      - "Can you lay the rag on the cutting board?"
      - "Place the cleaning cloth on top of the pink board."
      - "The chopping board is sticky with onion juice, it needs a wipe."
      - "I just cut some beetroot and the board is a mess, bring the thing I clean with over to it."
      - "You should leave the cloth on the board so I can scrub it later."

  marker_in_wire_basket:
    group: novel_test
    target: marker
    placement: wire_basket
    relation: "in"
    distractors: [phone, glue_stick, rag, charger]
    time_limit: 180
    direct: "Put the marker in the olive wire basket."
    test:
      - "Would you put the marker into the wire basket?"
      - "The red marker goes in the olive basket."
      - "My pens keep rolling off the desk; keep the marker in the basket instead."
      - "Tidy up the felt pen, the basket is where it belongs."
      - "You can stash the thing I write on boxes with in the wire basket."

  phone_on_hand_wide:
    group: hri_static_test
    target: phone
    placement: hand_wide
    relation: "on"
    distractors: [charger, glue_stick, marker, rag, pencil_box]
    time_limit: 160
    direct: "Put the phone on the person's hand."
    intention: ["I want to call my friend.", "Could you pass me my phone?", "I need to check my messages.", "I want to text my mom."]

  marker_on_hand_small:
    group: hri_static_test
    target: marker
    placement: hand_small
    relation: "on"
    distractors: [phone, charger, glue_stick, rag, pencil_box]
    time_limit: 160
    direct: "Put the marker on the person's hand."
    intention: ["I want to write something on the whiteboard.", "I need to label this box.", "I want to draw a picture.", "Something to write with, please."]

  rag_on_hand_gloved:
    group: hri_static_test
    target: rag
    placement: hand_gloved
    relation: "on"
    distractors: [phone, charger, glue_stick, marker, pencil_box]
    time_limit: 160
    direct: "Put the rag on the person's hand."
    intention: ["I spilled my coffee on the desk.", "The table is dusty.", "I need to wipe my hands.", "Crumbs are everywhere."]

  gluestick_on_moving_hand_wide:
    group: hri_moving_test
    target: glue_stick
    placement: moving_hand_wide
    relation: "on"
    distractors: [phone, charger, marker, rag, pencil_box]
    time_limit: 220
    direct: "Put the glue stick on the person's hand."
    intention: ["I need to stick this photo into my notebook.", "I have to seal this envelope.", "I'm making a collage for my kid.", "My craft project needs some adhesive."]

  phone_on_moving_hand_small:
    group: hri_moving_test
    target: phone
    placement: moving_hand_small
    relation: "on"
    distractors: [charger, glue_stick, marker, rag, pencil_box]
    time_limit: 220
    direct: "Put the phone on the person's hand."
    intention: ["I'd like to make a quick call.", "I need to look up the address of the restaurant.", "I want to take a picture of this.", "I'd like to order a taxi."]

  marker_on_moving_hand_gloved:
    group: hri_moving_test
    target: marker
    placement: moving_hand_gloved
    relation: "on"
    distractors: [phone, charger, glue_stick, rag, pencil_box]
    time_limit: 220
    direct: "Put the marker on the person's hand."
    intention: ["I need to sign this package.", "Let me circle the answer on this sheet.", "I need to note down a phone number quickly.", "I want to color in this sketch."]

# Suites: which task groups (or task ids) and which instruction kinds; `split: test`
# marks the frozen test split (its trial seeds lie apart from every dev run's,
# eval.runner.trial_seed). `all` is every dev evaluation suite, `all-test` every test one.
suites:
  id-direct: {groups: [in_distribution], kinds: [direct]}
  id-intention: {groups: [in_distribution], kinds: [intention]}
  unseen-instruction: {groups: [in_distribution], kinds: [unseen]}
  novel-object: {groups: [novel], kinds: [unseen]}
  hri-static: {tasks: [phone_on_real_hand], kinds: [intention]}
  hri-moving: {tasks: [phone_on_moving_hand], kinds: [intention]}
  train: {groups: [in_distribution], kinds: [direct, intention]}
  id-direct-test: {groups: [in_distribution], kinds: [direct], split: test}
  id-intention-test: {groups: [in_distribution], kinds: [intention], split: test}
  unseen-instruction-test: {groups: [in_distribution], kinds: [test], split: test}
  novel-object-test: {groups: [novel_test], kinds: [direct, test], split: test}
  hri-static-test: {groups: [hri_static_test], kinds: [direct, intention], split: test}
  hri-moving-test: {groups: [hri_moving_test], kinds: [direct, intention], split: test}
  all: {suites: [id-direct, id-intention, unseen-instruction, novel-object, hri-static, hri-moving]}
  all-test: {suites: [id-direct-test, id-intention-test, unseen-instruction-test, novel-object-test, hri-static-test, hri-moving-test], split: test}
