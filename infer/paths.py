"""Checks of the output paths a command was given, made before any work starts: the shared
rule of posecore.outputs (docs/design.md, "Outputs and inputs"), re-exported for infer."""

from __future__ import annotations

from posecore.outputs import check_output_dir, check_output_file, check_overlaps

__all__ = ["check_output_dir", "check_output_file", "check_overlaps"]
