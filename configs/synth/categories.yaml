# bench/categories.py: scenes of any of the 12 PASCAL3D+ categories, for its training set
# (`--occlusion-level mixed`) and its held-out ladders (`--occlusion-level ladder`, L0-L3);
# the bench passes `--categories`. demo_train / demo_test's scenes, but:
# - one target per scene: targets of one scene share one camera distance (synth/sampler.py)
#   and built-in shapes are at real-world scale, so a bottle beside a bus would render a few
#   pixels tall (outdoor.yaml / indoor.yaml mix categories within `target_size_ratio`
#   instead); one target also gives every category its own scenes;
# - every category in the pool (2 built-in instances each as occluders): dataset.json then
#   declares all 12 cuboids, which c2f eval's confusions need to place an estimate of a
#   category the scene's target is not (the 2D rule, infer.matching); it also makes the
#   other categories the occluders half the time (category_occluder_share 0.5): a bus hides
#   a car, a sofa a chair.
name: c2f-categories
resolution: [320, 240]
samples: 8
categories: [car]
layout: stress  # occluders float on the camera ray (the physical default reaches L3 less often)
instances_per_category: 8
occluder_categories: [aeroplane, bicycle, boat, bottle, bus, car, chair, diningtable, motorbike,
                      sofa, train, tvmonitor]
targets_per_scene: [1, 1]
apparent_size: [0.3, 0.6]
template: studio
occlusion:
  level: mixed
  quotas: {0: 0.5, 1: 0.3, 2: 0.2}
  max_tries: 8
