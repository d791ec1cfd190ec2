# Living-room scenes of several categories: 2-3 targets of the indoor PASCAL3D+ categories side
# by side on a room's floor, hiding one another. Built-in shapes are at real-world scale (a
# bottle 0.11-0.16 m in bounding radius, a monitor 0.3-0.85 m, a chair 0.5-0.8 m, a table
# 0.65-1.3 m, a sofa 0.9-1.5 m) and one scene's targets share one camera distance, so:
# - target_size_ratio 5 keeps one scene's targets within 5x of each other in bounding radius:
#   a bottle beside a chair or a monitor (about 30 px tall at 320x240 when the chair fills
#   0.45 of the width), never beside a sofa (6-13x: a bottle about 14 px tall);
# - template room: a 32 m x 32 m floor walled 8 m high (camera distances up to 16 m; a sofa
#   group of three needs about 9 m), so the walls and floor take the scene's materials;
# - layout physical: every object stands on the floor, upright (bottles too: the floor, not a
#   table top, since physical layouts do not stack), occluders on the floor between camera
#   and target, no two meshes interpenetrating; its occluders reach L3 rarely, hence quotas
#   up to L2;
# - occluder_categories: the same five (all already targets: no extra pool entries), so an
#   occluding category shape is furniture, never a car; same_category_share 0.25 keeps
#   chairs behind chairs (scale 1, labelled targets when visible); category_occluder_share 0.8
#   makes 80% of the other occluders another category's shape (a table hides a chair): 60% of
#   all, the last 15% generic shapes (boxes, cylinders: cartons, bins). Other categories'
#   occluders are scaled to their target's apparent size, as in every preset.
name: c2f-indoor
resolution: [320, 240]
samples: 8
categories: [chair, sofa, diningtable, tvmonitor, bottle]
layout: physical
instances_per_category: 8
occluder_categories: [chair, sofa, diningtable, tvmonitor, bottle]
targets_per_scene: [2, 3]
target_size_ratio: 5.0
apparent_size: [0.3, 0.5]
template: room
occlusion:
  level: mixed
  quotas: {0: 0.3, 1: 0.4, 2: 0.3}
  max_tries: 8
  category_occluder_share: 0.8
  same_category_share: 0.25
