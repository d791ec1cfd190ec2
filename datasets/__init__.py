"""datasets: what works on any dataset in the format, synthetic or real (bpy-free, no torch at
import): importers of real datasets (`c2f import`), validation (`c2f check`), scale
augmentation with texture padding (`c2f augment`) and 2D occlusion stress sets (`c2f occlude`).

Imports nothing of ours but posecore, so that synth and train may reuse it.
"""

__all__: list[str] = []
