"""What a dataset's generator chain recorded: the generator of a dataset and those of the
datasets it derives from (`c2f augment` and `c2f occlude` keep the input's generator under
source.generator), and the occlusion level bins recorded nearest in it (generator.level_bins
or synth's config.occlusion.bins). Read by `c2f check` and by the derived-set commands
(datasets.derive), so that both read a dataset's levels in the same bins.
"""

from __future__ import annotations

from typing import Any

__all__ = ["generator_chain", "parse_level_bins", "recorded_level_bins"]


def generator_chain(generator: Any) -> list[dict[str, Any]]:
    """A dataset's generator and those of the datasets it derives from (`c2f augment` and
    `c2f occlude` keep the input's generator under source.generator), nearest first."""
    chain = []
    while isinstance(generator, dict) and len(chain) < 16:
        chain.append(generator)
        source = generator.get("source")
        generator = source.get("generator") if isinstance(source, dict) else None
    return chain


def parse_level_bins(value: Any) -> dict[int, tuple[float, float]]:
    """Level bins {level: (lo, hi)} from recorded data (a {level: [lo, hi]} mapping or a list
    indexed by level); ValueError when malformed."""
    try:
        items = value.items() if isinstance(value, dict) else enumerate(value)
        return {int(k): (float(b[0]), float(b[1])) for k, b in items}
    except (TypeError, ValueError, IndexError, KeyError):
        raise ValueError(f"malformed level bins {value!r:.80}") from None


def recorded_level_bins(generator: Any) -> Any:
    """The level bins recorded nearest in a dataset's generator chain (unparsed), or None."""
    recorded = [b for b in (_bins_in(g) for g in generator_chain(generator)) if b is not None]
    return recorded[0] if recorded else None


def _bins_in(generator: dict[str, Any]) -> Any:
    """The level bins a generator recorded: generator.level_bins or the synth config's
    config.occlusion.bins ({level: [lo, hi]}); None when it recorded none."""
    if "level_bins" in generator:
        return generator["level_bins"]
    config = generator.get("config")
    occlusion = config.get("occlusion") if isinstance(config, dict) else None
    return occlusion.get("bins") if isinstance(occlusion, dict) else None
