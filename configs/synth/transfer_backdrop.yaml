# Transfer test: demo_test.yaml with a photo behind every scene, from the test half of the
# built-in photos (synth.sampler.BUILTIN_BACKDROPS["test"]: clock, hubble_deep_field, moon,
# rocket, stereo_motorcycle); diverse.yaml shows only the train half, demo_train.yaml none.
name: c2f-transfer-backdrop
resolution: [320, 240]
samples: 8
categories: [car]
layout: stress  # occluders float on the camera ray (the physical default reaches L3 less often)
instances_per_category: 8
targets_per_scene: [1, 2]
apparent_size: [0.3, 0.6]
template: studio
backdrops: builtin
backdrop_subset: test
backdrop_p: 1.0
occlusion:
  level: "0"
  max_tries: 8
