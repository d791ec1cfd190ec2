# Street scenes of several categories: 2-3 targets of the outdoor PASCAL3D+ categories side by
# side on open ground, hiding one another's neighbours. Built-in shapes are at real-world
# scale (a bicycle about 0.9 m in bounding radius, a car 2.5 m, a bus 3.5-6.5 m, a train
# 8-13 m, an airliner up to 33 m) and one scene's targets share one camera distance, so:
# - target_size_ratio 4 keeps one scene's targets within 4x of each other in bounding radius:
#   a bicycle beside a car (3.6x at most), a bus beside a train, a small plane beside a bus;
#   never a bicycle beside a train, which would render a few pixels tall;
# - template studio: a 400 m ground plane and camera distances up to 200 m (an airliner
#   needs 140 m at 0.45 of the image width); the room's walls stop at 16 m;
# - layout physical: every object stands on the ground, upright (boats and aeroplanes too:
#   on a slipway, on the apron), occluders on the ground between camera and target, no two
#   meshes interpenetrating; its occluders reach L3 rarely, hence quotas up to L2;
# - occluder_categories: the same seven (all already targets: no extra pool entries), so an
#   occluding category shape is one of these, never a chair; same_category_share 0.25 keeps
#   cars behind cars (scale 1, labelled targets when visible); category_occluder_share 0.8
#   makes 80% of the other occluders another category's shape (a bus hides a car): 60% of
#   all, the last 15% generic shapes.
#   Other categories' occluders are scaled to their target's apparent size, as in every preset.
name: c2f-outdoor
resolution: [320, 240]
samples: 8
categories: [car, bus, motorbike, bicycle, train, boat, aeroplane]
layout: physical
instances_per_category: 8
occluder_categories: [car, bus, motorbike, bicycle, train, boat, aeroplane]
targets_per_scene: [2, 3]
target_size_ratio: 4.0
apparent_size: [0.3, 0.5]
template: studio
occlusion:
  level: mixed
  quotas: {0: 0.3, 1: 0.4, 2: 0.3}
  max_tries: 8
  category_occluder_share: 0.8
  same_category_share: 0.25
