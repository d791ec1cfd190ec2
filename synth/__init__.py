"""synth: seeded scene sampling (plain data), randomisation, occluder placement and the scene
writer of `c2f synth`. bpy-free except `synth.blender`, which importing `synth` never imports.
Commands that work on any dataset (check, augment, occlude, import) live in `datasets`."""

__all__: list[str] = []
