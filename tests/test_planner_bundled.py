"""The planner with the REAL bundled generator (model/assets/bundled.pt, loaded by
plan_and_generate itself) on mixed sentences: generated phrases, #Name fingerspelling and sgg
lexicon signs. The joins are checked from the test side, from meta["plan"] only (the planner's
own meta["joins"] verdicts are not used): no new KALS violation, bounded speed, constant bones."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from signgen.core import kals
from signgen.core import kinematics as kin
from signgen.core.sequence import KeypointSequence
from signgen.model import inference
from signgen.planner import joins, planner
from signgen.planner.lexicon import Lexicon
from signgen.planner.planner import PlannedSigning, plan_and_generate

SENTENCES = {
    "phrase, name, four signs": ("morgen gewitter #Anna kleine kinder essen pizza", 1),
    "signs between phrases": ("heute regen #Eva pizza und schnee", 2),
    "names around a forced phrase": ("#Jürgen essen [im norden sonne] #Bob kinder", 3),
}
RULES = ("bone_length", "joint_angle", "torso")
# a join's fastest frame vs the sentence's 99th-percentile sign frame (0.61 seen)
JOIN_TO_SIGN_SPEED = 1.0


@pytest.fixture(scope="module")
def lexicon(shared_data: Path) -> Lexicon:
    return Lexicon([shared_data / "fingerspelling", shared_data / "lexicon_sgg"])


@pytest.fixture(scope="module")
def signed(lexicon: Lexicon) -> dict[str, PlannedSigning]:
    if not inference.BUNDLED.is_file():
        pytest.fail(f"the bundled checkpoint is missing: {inference.BUNDLED}")
    return {name: plan_and_generate(text, sign_language="sgg", lexicon=lexicon, seed=seed)
            for name, (text, seed) in SENTENCES.items()}


def _clip_ranges(seq: KeypointSequence) -> list[tuple[int, int]]:
    """[start, stop) of every clip (each letter, sign and generated phrase), in order."""
    ranges = []
    for item in seq.meta["plan"]:
        if item["kind"] == "fingerspelled":
            ranges += [(l["start"], l["stop"]) for l in item["letters"]]
        else:
            ranges.append((item["start"], item["stop"]))
    return ranges


def _join_ranges(seq: KeypointSequence) -> list[tuple[int, int]]:
    """The frames between the clips, with the lead-in from and the lead-out to the rest pose."""
    ranges = _clip_ranges(seq)
    edges = [0, *[v for r in ranges for v in r], seq.num_frames]
    return [(a, b) for a, b in zip(edges[::2], edges[1::2])]


def _steps(joints: np.ndarray) -> np.ndarray:
    """Per frame step, the fastest joint (shoulder widths per frame)."""
    return np.linalg.norm(np.diff(joints.astype(np.float64), axis=0), axis=-1).max(axis=1)


def test_the_plan_mixes_all_three_kinds_with_the_bundled_generator(signed):
    generator = planner._BUNDLED.get("generator")
    assert isinstance(generator, inference.Generator)  # loaded by plan_and_generate itself
    assert Path(generator.checkpoint).with_suffix(".pt") == inference.BUNDLED
    for name, result in signed.items():
        kinds = {kind for _, kind in result.words}
        assert kinds == {"generated", "fingerspelled", "lexicon"}, (name, result.words)
        seq = result.sequence
        assert seq.fps == 25.0 and np.isfinite(seq.joints).all()
        ranges = _clip_ranges(seq)
        assert all(a < b for a, b in ranges)
        assert all(b1 < a2 for (_, b1), (a2, _) in zip(ranges, ranges[1:]))  # a join between
        assert 0 < ranges[0][0] and ranges[-1][1] < seq.num_frames  # lead-in and lead-out
        # it starts and ends one in-between step away from the rest pose
        rest = joins.from_directions(joins.REST_DIRECTIONS[None], joins.REFERENCE_BONE_LENGTHS)[0]
        off = np.linalg.norm(seq.joints[[0, -1]] - rest[None], axis=-1).max(axis=1)
        assert (off < 0.05).all(), (name, off)
    assert [w for w, k in signed["names around a forced phrase"].words if k == "generated"] == \
        ["im", "norden", "sonne"]


def test_generated_phrases_are_the_generators_motion(signed, lexicon: Lexicon):
    """The frames of a generated item are the bundled model's output for that phrase, fitted to
    the reference signer (nothing else replaced them)."""
    generator = planner._BUNDLED["generator"]
    checked = 0
    for name, result in signed.items():
        seq, seed = result.sequence, SENTENCES[name][1]
        for item in seq.meta["plan"]:
            if item["kind"] != "generated":
                continue
            direct = generator.generate(item["text"], language="de", seed=seed, speed=1.0,
                                        rest=False)  # the planner eases the whole plan
            fitted, _ = joins.fit_to_reference(direct)
            assert item["stop"] - item["start"] == fitted.num_frames, (name, item["text"])
            shown = seq.joints[item["start"]:item["stop"]]
            assert np.allclose(shown, fitted.joints, atol=1e-4), (name, item["text"])
            assert _steps(shown).max() > 0.01  # it moves
            checked += 1
    assert checked >= 4


def test_joins_add_no_kals_violation(signed):
    """Recomputed with core.kals.check: a rule broken inside a join (bone length, joint angle,
    torso) is also broken in the clip before or after it; joint angles inside a join stay
    between the two poses it joins."""
    unsigned = [k for k, n in enumerate(kin.ANGLE_NAMES) if "wrist" not in n]
    joins_seen = 0
    for name, result in signed.items():
        seq = result.sequence
        check = kals.check(seq.joints)
        clips = [(0, 1), *_clip_ranges(seq), (seq.num_frames - 1, seq.num_frames)]  # rest ends
        angles = kin.joint_angles(seq.joints.astype(np.float64))
        for (a, b), before, after in zip(_join_ranges(seq), clips, clips[1:]):
            if b <= a:
                continue
            joins_seen += 1

            def broken(lo: int, hi: int) -> set[tuple[str, str, str]]:
                return {(s.rule, s.joint, s.detail) for s in check.spans
                        if s.rule in RULES and s.start < hi and s.end >= lo}

            new = broken(a, b) - broken(*before) - broken(*after)
            assert not new, (name, (a, b), sorted(new))
            ends = angles[[max(a - 1, 0), min(b, seq.num_frames - 1)]][:, unsigned]
            inside = angles[a:b, unsigned]
            low, high = ends.min(axis=0) - 0.5, ends.max(axis=0) + 0.5
            assert ((inside >= low) & (inside <= high)).all(), (name, (a, b))
    assert joins_seen >= 20


def test_joins_move_no_faster_than_the_signs(signed):
    worst = []
    for name, result in signed.items():
        seq = result.sequence
        steps = _steps(seq.joints)
        in_sign = np.concatenate([steps[a:b - 1] for a, b in _clip_ranges(seq) if b - a > 1])
        bound = JOIN_TO_SIGN_SPEED * np.percentile(in_sign, 99)
        for a, b in _join_ranges(seq):
            across = steps[max(a - 1, 0):min(b, steps.size)]  # into, through and out of it
            assert across.max() <= bound, (name, (a, b), across.round(3), round(bound, 3))
            worst.append(across.max() / np.percentile(in_sign, 99))
    assert max(worst) > 0.3  # the joins do move (the bound is not vacuous)


def test_bone_lengths_are_constant_across_joins(signed):
    for name, result in signed.items():
        lengths = kin.bone_lengths(seq := result.sequence.joints.astype(np.float64))
        assert np.allclose(lengths, lengths[:1], rtol=1e-4, atol=1e-5), name
        for a, b in _join_ranges(result.sequence):  # a join's bones are its neighbours' bones
            if 0 < a and b < seq.shape[0]:
                assert np.allclose(lengths[a - 1:b + 1], lengths[a - 1], rtol=1e-4, atol=1e-5)
