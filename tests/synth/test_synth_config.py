"""Bad synth input gives a clear error before any rendering (no bpy needed)."""

import numpy as np
import pytest

from c2f import cli
from synth.config import ConfigError, load_config
from synth.occluder_placement import bisect_offset, measure


@pytest.mark.parametrize(
    "overrides, match",
    [
        ({"samples": -1}, "samples"),
        ({"categories": ["spaceship"]}, "categories: unknown"),
        ({"occlusion.bins": {1: [0.2, 1.4]}}, r"occlusion.bins\[1\]"),
        ({"occlusion.level": "7"}, "occlusion.level"),
        ({"resolution": [0, 10]}, "resolution"),
        ({"targets_per_scene": [3, 1]}, "targets_per_scene"),
        ({"meshes": "/nonexistent/meshes"}, "meshes: folder not found"),
        ({"textures": "/nonexistent/textures"}, "textures: folder not found"),
        ({"occlusion.quotas": {0: 0.5, 1: 0.2}}, "quotas"),
    ],
)
def test_impossible_config_rejected(overrides, match):
    with pytest.raises(ConfigError, match=match):
        load_config(None, overrides)


def test_unknown_yaml_key_rejected(tmp_path):
    p = tmp_path / "x.yaml"
    p.write_text("sampels: 4\n")
    with pytest.raises(ConfigError, match=r"unknown key.*sampels"):
        load_config(p)


def test_cli_reports_config_errors_with_exit_2(tmp_path, capsys):
    code = cli.main(["synth", "--out", str(tmp_path / "o"), "--categories", "spaceship"])
    assert code == 2
    assert "categories: unknown" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()  # nothing written


def test_measure_known_values():
    full0 = np.zeros((4, 6), bool)
    full0[:, :4] = True  # 16 px, columns 0-3
    id_map = np.zeros((4, 6), np.int32)
    id_map[:, :4] = 1  # gt 0 front everywhere...
    id_map[:2, :2] = 2  # ...except 4 px covered by gt 1
    stats = measure(id_map, {0: full0}, {0: 20})
    s = stats[0]
    assert s.full_in == 16 and s.visible == 12
    assert s.occ_ratio == pytest.approx(4 / 16)
    assert s.trunc_ratio == pytest.approx(4 / 20)
    assert s.occluders == {1: 4}


def test_bisect_offset_monotone():
    off = bisect_offset(lambda o: max(0.0, 1.0 - o / 2.0), 0.3, hi=3.0)
    assert off == pytest.approx(1.4, abs=1e-3)
