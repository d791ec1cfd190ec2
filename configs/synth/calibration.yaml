# Held-out scenes to fit `c2f calibrate` on (never a test set): demo_test.yaml's cars and
# occluders, with a real photo behind half the scenes, from the TRAIN half of the built-in
# photos (synth.sampler.BUILTIN_BACKDROPS["train"]; the transfer sets and the shipped model's
# reliability figures use the test half). The estimator's false estimates on photo texture
# (people, hedges, roads in real photos) are what a calibration fitted on the studio's plain
# backgrounds never sees, so it rates them like the studio's rare false positives: too high.
# Render one split per level with --occlusion-level 0..3, as the demo's val splits.
name: c2f-calibration
resolution: [320, 240]
samples: 8
categories: [car]
layout: stress
instances_per_category: 8
targets_per_scene: [1, 2]
apparent_size: [0.3, 0.6]
template: studio
backdrops: builtin
backdrop_subset: train
backdrop_p: 0.5
occlusion:
  level: "0"
  max_tries: 8
