"""Class 5 of issue #27: every field of a predictions file is validated where it is read
(infer.predictions.read), by each command that reads one: `c2f eval` and `c2f merge`. A bad
file is named with its field (exit 2, one line) and nothing is scored or written; the same
file with the field intact is scored (the control row)."""

from __future__ import annotations

import copy
import json
import math

import pytest

OBJ = {"category": "car", "score": 0.5, "cam_R_m2c": [1.0, 0, 0, 0, 1, 0, 0, 0, 1],
       "cam_t_m2c": [0.0, 0.0, 10000.0], "viewpoint": None}  # fmt: skip
IMAGE = {"split": "test", "scene_id": 0, "im_id": 0, "path": "x.png", "time_s": 0.1,
         "objects": [OBJ]}  # fmt: skip
DOC = {"schema_version": 1, "checkpoint": "x", "categories": ["car"], "images": [IMAGE]}


def _set(path: str, value):
    """A mutation of DOC: `path` (dotted, list indices as numbers) set to `value`; a value of
    KeyError deletes the key."""

    def mutate(doc):
        *parents, last = [int(p) if p.isdigit() else p for p in path.split(".")]
        node = doc
        for p in parents:
            node = node[p]
        if value is KeyError:
            del node[last]
        else:
            node[last] = value
        return doc

    return mutate


def _twice(doc):
    doc["images"].append(copy.deepcopy(doc["images"][0]))
    return doc


O = "images.0.objects.0"
ROWS = [
    ("score-nan", _set(f"{O}.score", math.nan), r"images\[0\]\.objects\[0\]\.score: expected a "
     r"finite number, got nan"),
    ("score-inf", _set(f"{O}.score", math.inf), r"objects\[0\]\.score: expected a finite"),
    ("score-string", _set(f"{O}.score", "high"), r"objects\[0\]\.score: expected a finite"),
    ("score-missing", _set(f"{O}.score", KeyError), r"objects\[0\]\.score: missing field"),
    ("score-bool", _set(f"{O}.score", True), r"objects\[0\]\.score: expected a finite"),
    ("probability-2", _set(f"{O}.probability", 2.0), r"objects\[0\]\.probability: expected a "
     r"number in \[0, 1\]"),
    ("category-int", _set(f"{O}.category", 3), r"objects\[0\]\.category: expected a name"),
    ("rotation-8", _set(f"{O}.cam_R_m2c", [1.0] * 8), r"objects\[0\]\.cam_R_m2c: expected 9 "
     r"numbers"),
    ("translation-strings", _set(f"{O}.cam_t_m2c", ["0", "0", "1"]),
     r"objects\[0\]\.cam_t_m2c: expected 3 numbers"),
    ("viewpoint-list", _set(f"{O}.viewpoint", [1, 2]), r"objects\[0\]\.viewpoint: expected an "
     r"object or null"),
    ("object-a-list", _set(O, [1]), r"images\[0\]\.objects\[0\]: expected an object, got list"),
    ("objects-a-dict", _set("images.0.objects", {}), r"images\[0\]\.objects: expected a list"),
    ("scene-id-negative", _set("images.0.scene_id", -1), r"images\[0\]\.scene_id: expected an "
     r"integer >= 0, got -1"),
    ("scene-id-float", _set("images.0.scene_id", 0.5), r"images\[0\]\.scene_id: expected an "
     r"integer >= 0, got 0\.5"),
    ("im-id-string", _set("images.0.im_id", "0"), r"images\[0\]\.im_id: expected an integer"),
    ("im-id-missing", _set("images.0.im_id", KeyError), r"images\[0\]\.im_id: missing field"),
    ("split-a-number", _set("images.0.split", 3), r"images\[0\]\.split: expected a split name"),
    ("time-nan", _set("images.0.time_s", math.nan), r"images\[0\]\.time_s: expected a finite"),
    ("image-a-string", _set("images.0", "x.png"), r"images\[0\]: expected an object, got str"),
    ("duplicate-image", _twice, r"images\[1\]: image test/0/0 \(split/scene_id/im_id\) is also "
     r"images\[0\]"),
    ("top-a-list", lambda d: [d], r"p\.json: expected a JSON object at the top, got list"),
    ("images-missing", _set("images", KeyError), r"p\.json\.images: missing field"),
    ("images-a-dict", _set("images", {}), r"p\.json\.images: expected a list, got dict"),
    ("schema-string", _set("schema_version", "1"), r"p\.json\.schema_version: expected 1"),
    ("categories-a-string", _set("categories", "car"), r"p\.json\.categories: expected a list "
     r"of names"),
    ("checkpoint-a-number", _set("checkpoint", 7), r"p\.json\.checkpoint: expected a string"),
    ("run-a-list", _set("run", []), r"p\.json\.run: expected an object"),
]  # fmt: skip
COMMANDS = {
    "eval": ["eval", "--pred", "{P}", "--gt", "{DS}", "--out", "{W}/m.json"],
    "merge": ["merge", "{P}", "--out", "{W}/merged.json"],
}


@pytest.mark.parametrize("command", sorted(COMMANDS))
@pytest.mark.parametrize(("mutate", "named"), [pytest.param(m, n, id=i) for i, m, n in ROWS])
def test_a_bad_prediction_field_is_named(hardening_inputs, tmp_path, refused, command, mutate,
                                         named):  # fmt: skip
    pred = tmp_path / "p.json"
    pred.write_text(json.dumps(mutate(copy.deepcopy(DOC))))
    where = {"P": pred, "DS": hardening_inputs["DS"], "W": tmp_path}
    argv = [a.format(**where) for a in COMMANDS[command]]
    refused(argv, 2, named, tmp_path)


def test_the_intact_file_is_scored(hardening_inputs, tmp_path, refused):
    pred = tmp_path / "p.json"
    pred.write_text(json.dumps(DOC))
    argv = ["eval", "--pred", pred, "--gt", hardening_inputs["DS"]]
    refused(argv, 0, r"", tmp_path)
