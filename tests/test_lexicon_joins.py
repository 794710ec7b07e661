"""Joins between signs and letters on the real lexicons: hand shapes kept, no jumps, constant
bone lengths, no KALS violation made by an in-between."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from signgen.core import kals
from signgen.core import kinematics as kin
from signgen.core.io.skels import read_skels
from signgen.core.sequence import KeypointSequence
from signgen.core.skeleton import BONES, HAND_SIZE, MIRROR_INDEX, mirror_sagittal
from signgen.planner import joins
from signgen.planner.lexicon import Lexicon, match_key
from signgen.planner.planner import LETTER_HOLD_S, plan_and_generate

MAX_SPEED = 0.12  # planner's in-between speed cap at speed 1 (shoulder widths per frame)
LETTER_SPEED = 0.2  # ... between the letters of one fingerspelled word
TORSO_DIP = 0.1  # deepest hand joint a join may newly put in the torso box (shoulder widths)


@pytest.fixture(scope="module")
def lexicon(shared_data: Path) -> Lexicon:
    return Lexicon([shared_data / "fingerspelling", shared_data / "lexicon_sgg"])


class _Phoenix:
    """`Generator.generate` test double answering with real PHOENIX14T dev sequences."""

    def __init__(self, shared_data: Path) -> None:
        self.clips = read_skels(shared_data / "phoenix14t_pt50" / "dev.skels")

    def generate(self, text: str, *, language: str = "de", seed: int = 0,
                 speed: float = 1.0, rest: bool = True) -> KeypointSequence:
        clip = self.clips[(seed + len(text)) % len(self.clips)]
        return clip.slice_frames(0, min(clip.num_frames, 15 * len(text.split())))


@pytest.fixture(scope="module")
def plans(lexicon: Lexicon, shared_data: Path) -> dict[str, KeypointSequence]:
    phoenix = _Phoenix(shared_data)
    cases = {"sgg signs": ("kleine kinder essen pizza", "sgg"), "gsg name": ("#Jürgen", "gsg"),
             "ise name": ("#Giuseppe", "ise"), "cse name": ("#Ondřej", "cse"),
             "mixed": ("[morgen gewitter] #Anna pizza [und schauer]", "sgg")}
    return {name: plan_and_generate(text, sign_language=lang, lexicon=lexicon,
                                    generator=phoenix).sequence
            for name, (text, lang) in cases.items()}


def test_reference_signer_comes_from_the_shared_data(lexicon: Lexicon, shared_data: Path):
    phoenix = np.concatenate([s.joints for s in read_skels(shared_data / "phoenix14t_pt50" /
                                                           "train.skels")])
    body = np.median(kin.bone_lengths(phoenix), axis=0)  # normalised: shoulder width 1
    mirror = [BONES.index((int(MIRROR_INDEX[p]), int(MIRROR_INDEX[c]))) for p, c in BONES]
    body = 0.5 * (body + body[mirror])
    lengths = []
    for group in lexicon.letters.values():
        for entries in group.values():
            clip = lexicon.clip(entries[0])
            values = kin.bone_lengths(clip.joints)
            values[~kin.bone_mask(clip.mask)] = np.nan
            lengths.append(values)
    lengths = np.concatenate(lengths)
    hand = np.array([np.nanmedian(np.concatenate([lengths[:, b], lengths[:, mirror[b]]]))
                     for b in range(len(BONES))])
    chain = [BONES.index((29, 38)), BONES.index((38, 39)), BONES.index((39, 40)),
             BONES.index((40, 41))]  # right wrist -> middle tip
    expected = body.copy()
    hand_bones = np.concatenate([joins.GROUPS["left_hand"], joins.GROUPS["right_hand"]])
    expected[hand_bones] = hand[hand_bones] * body[chain].sum() / hand[chain].sum()
    assert np.allclose(joins.REFERENCE_BONE_LENGTHS, expected, rtol=0.02, atol=2e-3)


def test_rest_pose_is_kinematically_valid():
    rest = joins.rest_pose()
    result = kals.check(rest[None], reference_lengths=joins.REFERENCE_BONE_LENGTHS)
    assert result.spans == [] and result.kvr == 1.0
    assert np.allclose(kin.bone_lengths(rest), joins.REFERENCE_BONE_LENGTHS)
    assert np.allclose(rest, mirror_sagittal(rest), atol=1e-9)  # both sides alike


def test_fit_keeps_reference_lengths_and_the_image_plane(lexicon: Lexicon):
    clip = lexicon.clip(lexicon.words["sgg"]["kinder"][0])
    fitted, report = joins.fit_to_reference(clip)
    lengths = kin.bone_lengths(fitted.joints)
    assert np.allclose(lengths, joins.REFERENCE_BONE_LENGTHS[None], rtol=1e-5, atol=1e-6)
    assert "left_hand" in report.rest_groups  # never seen in this recording
    assert np.all(fitted.confidence > 0)
    # lifted arm bones keep the recorded x-y projection wherever the reference is long enough
    source = kin.bone_vectors(clip.joints)[..., :2]
    out = kin.bone_vectors(fitted.joints)[..., :2]
    seen = kin.bone_mask(clip.mask)
    arms = np.concatenate([joins.GROUPS["left_arm"], joins.GROUPS["right_arm"]])
    for b in arms:
        fits = seen[:, b] & (np.linalg.norm(source[:, b], axis=-1)
                             < joins.REFERENCE_BONE_LENGTHS[b])
        assert fits.sum() > 10
        assert np.allclose(out[fits, b], source[fits, b], atol=1e-4)
    # and the hand keeps its recorded 3-D bone directions
    hand = joins.GROUPS["right_hand"]
    frames = seen[:, hand].all(axis=1)
    d_in = joins.bone_directions(clip.joints)[frames][:, hand]
    d_out = joins.bone_directions(fitted.joints)[frames][:, hand]
    assert np.allclose(d_in, d_out, atol=1e-4)


def _align(hand: np.ndarray) -> np.ndarray:
    """Wrist at the origin, unit RMS size (orientation kept: it is part of a letter)."""
    hand = hand - hand[:1]
    return hand / np.sqrt((hand ** 2).sum(axis=-1).mean())


def _procrustes_error(a: np.ndarray, b: np.ndarray) -> float:
    """Mean per-joint distance of two aligned hands after the best rotation (shape only)."""
    a, b = _align(a), _align(b)
    u, _, vt = np.linalg.svd(b.T @ a)
    d = np.sign(np.linalg.det(u @ vt))
    rotation = u @ np.diag([1.0, 1.0, d]) @ vt
    return float(np.linalg.norm(b @ rotation - a, axis=-1).mean())


LANGUAGES = ["ase", "asq", "bzs", "cse", "csq", "eso", "fsl", "gsg", "gss", "ise", "jos", "lls",
             "mfs", "psr", "sgg", "ssp", "svk", "swl", "tsm", "ukl"]


def test_the_hand_shape_test_covers_every_alphabet(lexicon: Lexicon):
    assert sorted(lexicon.letters) == LANGUAGES


@pytest.mark.parametrize("lang", LANGUAGES)
def test_letters_show_the_recorded_hand_shape(lexicon: Lexicon, lang: str):
    """Every letter of every alphabet (about 0.3 s a language): the hand shown at the middle of
    the letter has its recording's bone directions, per-joint positions close to the
    recording's, and is closer to its own recording than to the other letters'."""
    alphabet = lexicon.alphabet(lang)
    assert len(alphabet) >= 20
    text = " ".join("#" + letter for letter in alphabet)  # one word each: "Ö Ö" is not "ÖÖ"
    seq = plan_and_generate(text, sign_language=lang, lexicon=lexicon).sequence
    letters = [letter for item in seq.meta["plan"] for letter in item["letters"]]
    assert [l["letter"] for l in letters] == alphabet
    recorded, shown, shape_errors = {}, {}, []
    for letter in letters:
        # the letter's own row (tsm: "I" is dotless, "İ" the dotted i), and the file it names
        entry = lexicon.letters[lang][match_key(letter["letter"], lang)][0]
        assert letter["source"] == str(entry.path), letter
        clip = lexicon.clip(entry)
        start, stop = letter["recording_frames"]
        k = (letter["stop"] - letter["start"]) // 2
        at = start + min(k, stop - start - 1)
        frame = clip.joints[at]
        seen = clip.mask[at]
        if letter["mirrored"]:
            frame, seen = mirror_sagittal(frame), seen[MIRROR_INDEX]
        out = seq.joints[letter["start"] + k]
        if not letter["moving"]:  # a static letter's shape is held for its duration
            assert letter["stop"] - letter["start"] >= round(LETTER_HOLD_S * 25)
        root = joins.HAND_START[letter["hand"]]
        recorded[letter["letter"]] = frame[root:root + HAND_SIZE].astype(np.float64)
        shown[letter["letter"]] = out[root:root + HAND_SIZE].astype(np.float64)
        shape_errors.append(_procrustes_error(shown[letter["letter"]], recorded[letter["letter"]]))
        # the same bone directions as the recording: its hand shape and orientation, on the
        # signing hand and on a second hand seen in the recording (two-handed letters)
        for side in ("left", "right"):
            if side != letter["hand"] and not seen[joins.HAND_START[side]:][:HAND_SIZE].all():
                continue
            bones = joins.GROUPS[f"{side}_hand"]
            d_rec = joins.bone_directions(frame)[bones]
            d_out = joins.bone_directions(out)[bones]
            angles = np.degrees(np.arccos(np.clip((d_rec * d_out).sum(-1), -1.0, 1.0)))
            assert np.median(angles) < 0.5, (letter["letter"], side, angles.round(1))
    own, best_other = [], []
    for name, hand in shown.items():
        error = {other: float(np.linalg.norm(_align(hand) - _align(rec), axis=-1).mean())
                 for other, rec in recorded.items()}
        own.append(error.pop(name))
        best_other.append(min(error.values()))
    own, best_other = np.array(own), np.array(best_other)
    # positions (the reference signer's hand proportions) stay close to the recording's, and
    # closer to it than to any other letter of the alphabet
    assert np.median(own) < 0.12, own.round(3)
    assert np.median(shape_errors) < 0.12, np.round(shape_errors, 3)
    # at most 5 % of the letters (rounded: 2 of jos' 38) nearer another letter's recording:
    # measured, jos' alef variants (ا, آ, إ) share one hand shape and differ in movement,
    # and 2 of them are nearer a variant's recording (1 before the finger depth was chosen)
    misses = int((own >= best_other).sum())
    assert misses <= round(0.05 * len(own)), dict(zip(shown, (own < best_other)))


def _steps(seq: KeypointSequence) -> np.ndarray:
    return np.linalg.norm(np.diff(seq.joints.astype(np.float64), axis=0), axis=-1).max(axis=1)


def test_joins_have_no_jumps(plans: dict[str, KeypointSequence]):
    cut_jumps = 0
    for name, seq in plans.items():
        steps = _steps(seq)
        for join in seq.meta["joins"]:
            start, stop = join["start"], join["stop"]
            across = steps[max(start - 1, 0):min(stop, steps.size)]  # into, through and out of it
            assert join["max_speed"] in (MAX_SPEED, LETTER_SPEED)
            assert across.max() <= 1.25 * join["max_speed"], (name, join, across.round(3))
            if 0 < start and stop < seq.num_frames:
                cut = np.linalg.norm(seq.joints[stop] - seq.joints[start - 1], axis=-1).max()
                cut_jumps += cut > 2.5 * join["max_speed"]  # what cutting would have done
        # the in-betweens are no faster than the signing itself
        inside = np.ones(steps.size, dtype=bool)
        for join in seq.meta["joins"]:
            inside[max(join["start"] - 1, 0):join["stop"]] = False
        assert steps[~inside].max() <= max(1.25 * LETTER_SPEED, np.percentile(steps[inside], 99))
    assert cut_jumps >= 5  # the test sentences do need real in-betweens


def test_bone_lengths_constant_across_joins(plans: dict[str, KeypointSequence]):
    for name, seq in plans.items():
        lengths = kin.bone_lengths(seq.joints)
        assert np.allclose(lengths, joins.REFERENCE_BONE_LENGTHS[None], rtol=1e-4, atol=1e-5), name


def test_every_join_passes_the_kals_check(plans: dict[str, KeypointSequence]):
    for name, seq in plans.items():
        result = kals.check(seq.joints, reference_lengths=joins.REFERENCE_BONE_LENGTHS)
        assert not [s for s in result.spans if s.rule == "bone_length"], name
        for join in seq.meta["joins"]:
            new = [entry.split(":") for entry in join["new_kals"]]
            assert all(rule == "torso" for rule, _, _ in new), (name, join)
            # two-handed cse letters: the other hand's fingers dip into the torso box between
            # letters (per joint; the arm swing cannot clear them all): only shallow dips
            dips = [s.peak for s in result.spans if s.rule == "torso"
                    and s.joint in {joint for _, joint, _ in new}
                    and s.start < join["stop"] and s.end >= join["start"]]
            assert max(dips, default=0.0) <= TORSO_DIP, (name, join, max(dips, default=0.0))
        # the joint angles of every in-between stay between the two poses it joins
        angles = kin.joint_angles(seq.joints)
        for join in seq.meta["joins"]:
            start, stop = join["start"], join["stop"]
            if start == 0 or stop >= seq.num_frames:
                continue
            ends = angles[[start - 1, stop]]
            inside = angles[start:stop]
            unsigned = [k for k, n in enumerate(kin.ANGLE_NAMES) if "wrist" not in n]
            low, high = ends[:, unsigned].min(axis=0) - 0.5, ends[:, unsigned].max(axis=0) + 0.5
            assert ((inside[:, unsigned] >= low) & (inside[:, unsigned] <= high)).all(), (name, join)


def _arm_pose(upper: tuple[float, float, float], fore: tuple[float, float, float]) -> np.ndarray:
    """Rest directions with the right arm moved, the hand carried along with the forearm."""
    rest_local = joins.to_local(joins.REST_DIRECTIONS[None])[0]
    moved = joins.REST_DIRECTIONS.copy()
    moved[joins.GROUPS["right_arm"]] = [np.array(v) / np.linalg.norm(v) for v in (upper, fore)]
    local = joins.to_local(moved[None])[0]
    local[joins.GROUPS["right_hand"]] = rest_local[joins.GROUPS["right_hand"]]
    return joins.from_local(local[None])[0]


def test_in_between_goes_round_the_torso():
    down = _arm_pose((0.0, -1.0, 0.0), (0.0, -1.0, 0.0))         # hand beside the thigh
    across = _arm_pose((0.1, -1.0, 0.05), (1.0, -0.1, 0.25))     # hand in front of the left hip
    lengths = joins.REFERENCE_BONE_LENGTHS

    def hands_inside(directions: np.ndarray) -> int:
        depth = kals.torso_depth(joins.from_directions(directions, lengths))
        hands = np.r_[joins.HAND_START["left"]:joins.HAND_START["left"] + HAND_SIZE,
                      joins.HAND_START["right"]:joins.HAND_START["right"] + HAND_SIZE]
        return int((depth[:, hands].max(axis=1) > kals.KalsThresholds().torso_margin).sum())

    assert hands_inside(np.stack([down, across])) == 0
    straight = joins.transition(down[None], across[None], 12, avoid_torso=False)
    assert hands_inside(straight) > 0  # a plain blend would pass through the body
    assert hands_inside(joins.transition(down[None], across[None], 12)) == 0


def test_one_handed_left_letters_are_mirrored_to_the_dominant_hand(lexicon: Lexicon):
    seq = plan_and_generate("#Pippo", sign_language="ise", lexicon=lexicon).sequence
    letters = seq.meta["plan"][0]["letters"]
    assert [l["letter"] for l in letters] == ["P", "I", "pp", "O"]
    assert all(l["mirrored"] and l["hand"] == "right" for l in letters)  # ise signs left-handed
    left = plan_and_generate("#Pippo", sign_language="ise", lexicon=lexicon,
                             dominant_hand="left").sequence
    assert not any(l["mirrored"] for l in left.meta["plan"][0]["letters"])


def test_a_fingerspelled_word_stays_in_one_place(lexicon: Lexicon):
    seq = plan_and_generate("#Muhammad", sign_language="ase", lexicon=lexicon).sequence
    letters = seq.meta["plan"][0]["letters"]
    wrist = joins.ARM_JOINTS["right"][2]
    centres = np.array([np.median(seq.joints[l["start"]:l["stop"], wrist], axis=0) for l in letters])
    assert np.linalg.norm(centres - centres.mean(axis=0), axis=-1).max() < 0.02
    # the recordings themselves are made at different places
    recorded = []
    for letter in letters:
        clip = lexicon.clip(lexicon.letters["ase"][letter["letter"].lower()][0])
        fitted, _ = joins.fit_to_reference(clip.slice_frames(*letter["recording_frames"]))
        recorded.append(np.median(fitted.joints[:, wrist], axis=0))
    recorded = np.array(recorded)
    assert np.linalg.norm(recorded - recorded.mean(axis=0), axis=-1).max() > 0.1
    # and the arm still has the reference lengths, the hand its recorded directions
    assert np.allclose(kin.bone_lengths(seq.joints), joins.REFERENCE_BONE_LENGTHS[None],
                       rtol=1e-4, atol=1e-5)


def test_a_tied_word_is_steadied_on_the_dominant_hand(lexicon: Lexicon):
    """#Ondřej in cse: three letters signed with each hand (two-handed letters, not mirrored).
    The tie goes to the dominant hand, whatever the process's hash seed (it used to follow
    set order)."""
    dominant = "right"
    seq = plan_and_generate("#Ondřej", sign_language="cse", lexicon=lexicon).sequence
    letters = seq.meta["plan"][0]["letters"]
    hands = [l["hand"] for l in letters]
    assert hands.count("left") == hands.count("right") == 3
    assert not any(l["mirrored"] for l in letters)
    spread = {}
    for side in ("left", "right"):
        wrist = joins.ARM_JOINTS[side][2]
        c = np.array([np.median(seq.joints[l["start"]:l["stop"], wrist], axis=0) for l in letters])
        spread[side] = np.linalg.norm(c - c.mean(axis=0), axis=-1).max()
    assert spread[dominant] < 0.02 < spread["left" if dominant == "right" else "right"], spread


def test_fingerspelled_names_rarely_pass_a_hand_through_the_torso(lexicon: Lexicon):
    """The 20 alphabets x 5 names: in-between frames with a hand joint newly inside the torso
    box (neither end pose has it there). Measured 22 frames over 89 names, all cse two-handed
    letters (the sin^2 bump of before: 69; the upper-arm push before core.torso: 78)."""
    hands = np.r_[joins.HAND_START["left"]:joins.HAND_START["left"] + HAND_SIZE,
                  joins.HAND_START["right"]:joins.HAND_START["right"] + HAND_SIZE]
    margin = kals.DEFAULT_THRESHOLDS.torso_margin
    inside_frames, names, deepest = 0, 0, 0.0
    for language in sorted(lexicon.letters):
        for name in ("Anna", "Xavier", "Quentin", "Yvonne", "Kim"):
            try:
                seq = plan_and_generate("#" + name, sign_language=language, lexicon=lexicon).sequence
            except ValueError:  # a letter the alphabet does not have (Greek, Arabic, ...)
                continue
            names += 1
            depth = kals.torso_depth(seq.joints.astype(np.float64))[:, hands]
            for join in seq.meta["joins"]:
                start, stop = join["start"], join["stop"]
                ends = [f for f in (start - 1, stop) if 0 <= f < seq.num_frames]
                excused = (depth[ends] > margin).any(axis=0)
                inside = (depth[start:stop] > margin) & ~excused
                inside_frames += int(inside.any(axis=1).sum())
                deepest = max(deepest, float(depth[start:stop][inside].max(initial=0.0)))
    assert names >= 80
    assert inside_frames <= 26, inside_frames
    assert deepest <= 0.2, deepest
