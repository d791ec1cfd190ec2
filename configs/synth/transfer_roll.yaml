# Transfer test: demo_test.yaml with cameras rolled 15-30 degrees about the optical axis (either
# way), beyond training (demo_train.yaml: none; diverse.yaml: up to 10 degrees). The labels'
# theta records the roll.
name: c2f-transfer-roll
resolution: [320, 240]
samples: 8
categories: [car]
layout: stress  # occluders float on the camera ray (the physical default reaches L3 less often)
instances_per_category: 8
targets_per_scene: [1, 2]
apparent_size: [0.3, 0.6]
template: studio
roll_deg: [15.0, 30.0]
occlusion:
  level: "0"
  max_tries: 8
