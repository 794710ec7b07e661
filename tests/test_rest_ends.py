"""Every take starts and ends at rest (hands lowered, fingers relaxed), eased in and out no
faster than the take's own 99th-percentile speed: the bundled generator on 20 sentences it
never saw, and the planner's lexicon, fingerspelled and mixed takes."""
from __future__ import annotations

import csv

import numpy as np
import pytest

from signgen.core import kinematics as kin
from signgen.core import rest_pose as rp
from signgen.core import skeleton as sk
from signgen.planner import joins, planner
from signgen.model.data import load_corpus
from signgen.model.inference import Generator
from signgen.model.text import normalize_text

# a take's end frame counts as "at rest" within this distance (shoulder widths, worst joint):
# the generator holds the exact pose; the planner's first/last in-between frame is one eased
# step from it (measured 0.003-0.022)
PLANNER_REST_DISTANCE = 0.03


@pytest.fixture(scope="module")
def unseen_sentences(shared_data) -> list[str]:
    seen = {normalize_text(s.text, "de") for s in load_corpus(shared_data)["train"]}
    with (shared_data / "annotations" / "phoenix14t.dev.tsv").open(encoding="utf-8") as fh:
        texts = [row["text"] for row in csv.DictReader(fh, delimiter="\t")]
    out = [t for t in dict.fromkeys(texts) if normalize_text(t, "de") not in seen]
    return out[:20]


def _lowered_and_relaxed(pose: np.ndarray) -> None:
    for side in sk.SIDES:
        shoulder, elbow, wrist = sk.ARM_JOINTS[side]
        arm = np.linalg.norm(pose[elbow] - pose[shoulder]) + np.linalg.norm(pose[wrist] - pose[elbow])
        assert pose[wrist, 1] < pose[shoulder, 1] - 0.9 * arm  # the arm hangs (nearly straight)
    angles = kin.joint_angles(pose[None])[0]
    fingers = [i for i, n in enumerate(kin.ANGLE_NAMES) if n.endswith(("_mcp", "_pip", "_dip"))]
    assert (angles[fingers] < 40.0).all()


def _speed_ok(joints: np.ndarray, lead: int, tail: int) -> None:
    """No frame of the lead-in / lead-out moves faster than the signing's own p99 speed."""
    own = np.percentile(rp.frame_speeds(joints[lead:joints.shape[0] - tail]), 99)
    assert rp.frame_speeds(joints[:lead + 1]).max() <= own + 1e-5
    assert rp.frame_speeds(joints[joints.shape[0] - tail - 1:]).max() <= own + 1e-5


def test_generated_takes_rest_at_both_ends(unseen_sentences):
    assert len(unseen_sentences) == 20
    gen = Generator.load()
    for text in unseen_sentences:
        seq = gen.generate(text, language="de", seed=0)
        lead, tail = seq.meta["rest_frames"]
        assert lead > 4 and tail > 4
        j = seq.joints
        lengths = np.median(kin.bone_lengths(j[lead:j.shape[0] - tail]), 0)
        neutral = rp.neutral_pose(lengths)
        for end in (j[0], j[-1]):
            assert np.linalg.norm(end - neutral, axis=-1).max() < 0.02  # shoulder scale ~1 %
            _lowered_and_relaxed(end)
        np.testing.assert_allclose(j[0], j[-1], atol=1e-5)
        _speed_ok(j, lead, tail)
        assert len(seq.meta["phase_speed"]) == seq.num_frames
        raw = gen.generate(text, language="de", seed=0, rest=False)
        inner = j[lead:j.shape[0] - tail]  # the same frames, re-scaled to median width 1
        scale = np.linalg.norm(inner[:, sk.L_SHOULDER] - inner[:, sk.R_SHOULDER], axis=-1).mean() / \
            np.linalg.norm(raw.joints[:, sk.L_SHOULDER] - raw.joints[:, sk.R_SHOULDER], axis=-1).mean()
        assert abs(scale - 1.0) < 0.02
        np.testing.assert_allclose(inner, raw.joints * scale, atol=1e-4)


@pytest.mark.parametrize("text,language,kinds", [
    ("kleine kinder", "sgg", ["lexicon", "lexicon"]),
    ("#pizza", "sgg", ["fingerspelled"]),
    ("#abc", "gsg", ["fingerspelled"]),
    ("kleine kinder essen heute", "sgg", ["lexicon", "lexicon", "lexicon", "generated"]),
])
def test_planned_takes_rest_at_both_ends(text, language, kinds):
    out = planner.plan_and_generate(text, sign_language=language).sequence
    assert [p["kind"] for p in out.meta["plan"]] == kinds
    rest = joins.rest_pose()
    for end in (out.joints[0], out.joints[-1]):
        assert np.linalg.norm(end - rest, axis=-1).max() < PLANNER_REST_DISTANCE
        _lowered_and_relaxed(end)
    lead = out.meta["joins"][0]["stop"]
    tail = out.num_frames - out.meta["joins"][-1]["start"]
    assert out.meta["joins"][0]["start"] == 0 and out.meta["joins"][-1]["stop"] == out.num_frames
    _speed_ok(out.joints, lead, tail)
