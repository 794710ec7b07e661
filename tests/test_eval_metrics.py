"""Evaluation metrics on hand-computed cases and on real PHOENIX/DGS sequences."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from signgen.core import kinematics as kin
from signgen.model import data
from signgen.model.eval import metrics as M
from signgen.model.eval.backtranslate import RetrievalBackTranslator, words
from signgen.model.eval.fgd import FGD


@pytest.fixture(scope="module")
def corpus(shared_data: Path) -> data.Corpus:
    return data.load_corpus(shared_data, sources=("phoenix14t", "dgs_corpus"))


def _naive_dtw(cost: np.ndarray) -> float:
    ta, tb = cost.shape
    acc = np.full((ta + 1, tb + 1), np.inf)
    acc[0, 0] = 0.0
    for i in range(ta):
        for j in range(tb):
            acc[i + 1, j + 1] = cost[i, j] + min(acc[i, j], acc[i, j + 1], acc[i + 1, j])
    return float(acc[-1, -1])


def test_dtw_matches_the_textbook_recursion() -> None:
    rng = np.random.default_rng(0)
    for _ in range(40):
        cost = rng.random((rng.integers(1, 10), rng.integers(1, 10)))
        assert M.dtw(cost)[0] == pytest.approx(_naive_dtw(cost))
    total, length = M.dtw(np.zeros((3, 5)))
    assert total == 0.0 and 5 <= length <= 7  # a monotone 3x5 path has 5..7 cells


def test_dtw_mje_identical_shifted_and_delayed(corpus: data.Corpus) -> None:
    seq = corpus["test"][0].joints
    assert M.dtw_mje(seq, seq) == 0.0
    shifted = seq + np.array([0.1, 0.0, 0.0], dtype=np.float32)  # every joint 0.1 to the left
    # frame by frame the error is 0.1; warping may pair a frame with a closer one, never worse
    assert np.diag(M.frame_distances(shifted, seq)) == pytest.approx(0.1, abs=1e-5)
    assert 0.05 < M.dtw_mje(shifted, seq) <= 0.1 + 1e-6
    # a pause (held frames) costs nothing under DTW, unlike frame-by-frame error
    delayed = np.concatenate([np.repeat(seq[:1], 10, 0), seq])
    assert M.dtw_mje(delayed, seq) == pytest.approx(0.0, abs=1e-7)
    other = corpus["test"][1].joints
    assert M.dtw_mje(other, seq) > 0.05


def test_jerk_of_a_cubic_and_of_real_data(corpus: data.Corpus) -> None:
    t = np.arange(20, dtype=np.float64)
    joints = np.zeros((20, 50, 3))
    joints[..., 0] = (0.001 * t ** 3)[:, None]  # third difference = 6 * 0.001 everywhere
    assert M.jerk(joints) == pytest.approx(0.006)
    joints[..., 0] = (0.5 * t ** 2)[:, None]  # a parabola has no jerk
    assert M.jerk(joints) == pytest.approx(0.0, abs=1e-9)
    real = M.jerk(corpus["train"][0].joints)
    assert 0.0 < real < 0.05


def test_kvr_of_real_and_stretched_bone(corpus: data.Corpus) -> None:
    seq = corpus["test"][0]
    base = M.kvr(seq.joints, seq.mask)
    stretched = seq.joints.astype(np.float64).copy()
    frames = slice(10, 30)
    # stretch the right forearm by 20 % in 20 frames (move the hand with the wrist)
    direction = stretched[frames, 4] - stretched[frames, 3]
    offset = 0.2 * direction
    stretched[frames, 4] += offset
    stretched[frames, 29:50] += offset[:, None]
    worse = M.kvr(stretched, seq.mask)
    assert base > 0.5  # real PHOENIX signing: most frames valid under the calibrated limits
    # the 20 stretched frames become invalid; every other frame keeps its verdict
    from signgen.core import kals
    valid = kals.check(seq.joints, seq.mask,
                       thresholds=kals.KalsThresholds(limits=kals.calibrated_limits())).frame_valid
    valid[frames] = False
    assert worse == pytest.approx(valid.mean(), abs=1e-9)
    assert worse < base


def test_kvr_rules_split_kvr_into_bones_and_angles(corpus: data.Corpus) -> None:
    """The same real sequence with the right forearm stretched 20 % in 20 frames: the bone
    rule fails exactly there (one more bone off in each), the angle rule is unchanged, and
    KVR never exceeds either share."""
    seq = corpus["test"][0]
    before = M.kvr_rules(seq.joints, seq.mask)
    stretched = seq.joints.astype(np.float64).copy()
    frames = slice(10, 30)
    offset = 0.2 * (stretched[frames, 4] - stretched[frames, 3])
    stretched[frames, 4] += offset
    stretched[frames, 29:50] += offset[:, None]
    after = M.kvr_rules(stretched, seq.mask)
    t = seq.num_frames
    off_before = np.abs(np.nan_to_num(kin.bone_lengths(seq.joints)
                                      / kin.reference_bone_lengths(seq.joints, seq.mask) - 1))
    forearm_ok = (off_before[frames] <= 0.05).all(axis=1)  # frames that were bone-valid
    assert after["bone_rule_pct"] == pytest.approx(
        before["bone_rule_pct"] - 100.0 * forearm_ok.sum() / t, abs=1e-9)
    assert after["bones_off"] == pytest.approx(before["bones_off"] + 20 / t, abs=0.1)
    assert after["angle_rule_pct"] == pytest.approx(before["angle_rule_pct"])
    assert after["bones_off_hands"] == pytest.approx(before["bones_off_hands"])  # hand moved whole
    assert after["bones_off_body"] - before["bones_off_body"] == pytest.approx(
        after["bones_off"] - before["bones_off"])
    total = before["bones_off_hands"] + before["bones_off_body"]
    assert total == pytest.approx(before["bones_off"])
    assert before["bones_seen"] == 47.0  # PHOENIX: every bone seen in every frame
    for rules, joints in ((before, seq.joints), (after, stretched)):
        kvr = 100.0 * M.kvr(joints, seq.mask)
        assert kvr <= min(rules["bone_rule_pct"], rules["angle_rule_pct"]) + 1e-9


def test_ras() -> None:
    rng = np.random.default_rng(0)
    t = np.linspace(0, 4 * np.pi, 60)
    joints = np.zeros((60, 50, 3))
    joints[..., 0] = np.cumsum(1.0 + np.sin(t))[:, None] * 0.01
    true_speed = kin.speed(joints)
    assert M.ras(true_speed, joints) == pytest.approx(1.0)
    assert M.ras(-true_speed, joints) == pytest.approx(-1.0)
    # a prediction at another length is time-normalised first
    assert M.ras(M.resample_1d(true_speed, 30), joints) > 0.95
    assert abs(M.ras(rng.random(59), joints)) < 0.4


def test_hsic_independent_vs_dependent() -> None:
    rng = np.random.default_rng(0)
    a = rng.normal(size=(300, 4))
    independent = M.hsic(a, rng.normal(size=(300, 4)))
    dependent = M.hsic(a, a ** 2 + 0.01 * rng.normal(size=(300, 4)))
    assert independent < 0.2 * dependent
    assert M.hsic(a, a) > dependent * 0.9


def test_frechet_distance() -> None:
    mu, cov = np.zeros(3), np.eye(3)
    assert M.frechet_distance(mu, cov, mu, cov) == pytest.approx(0.0, abs=1e-9)
    assert M.frechet_distance(mu, cov, mu + 2.0, cov) == pytest.approx(12.0)
    # variances 1 vs 4 in every dim: tr(1 + 4 - 2*2) = 1 each
    assert M.frechet_distance(mu, cov, mu, 4 * cov) == pytest.approx(3.0)


def test_bleu_and_rouge_by_hand() -> None:
    ref = "the cat sat on the mat".split()
    assert M.bleu([ref], [ref]) == {"bleu1": 1.0, "bleu2": 1.0, "bleu3": 1.0, "bleu4": 1.0}
    hyp = "the cat the mat".split()
    # p1 = 4/4 ('the' x2 clipped to 2), p2 = 2/3 (the cat, the mat), BP = exp(1 - 6/4)
    scores = M.bleu([hyp], [ref])
    bp = np.exp(1 - 6 / 4)
    assert scores["bleu1"] == pytest.approx(bp)
    assert scores["bleu2"] == pytest.approx(bp * np.sqrt(2 / 3))
    assert scores["bleu4"] == 0.0  # no 4-gram match, no smoothing
    # LCS('the cat the mat', ref) = 4 -> P = 1, R = 4/6
    p, r = 1.0, 4 / 6
    assert M.rouge_l([hyp], [ref]) == pytest.approx((1 + 1.44) * p * r / (r + 1.44 * p))
    assert words("Am 12. August, 2 Grad!", "de") == ["am", "zwölften", "august", ",", "zwei",
                                                     "grad", "!"]
    assert words("今天5月", "zh") == ["今", "天", "五", "月"]


@pytest.mark.slow
def test_fgd_separates_real_from_broken_motion(corpus: data.Corpus, tmp_path: Path) -> None:
    import torch

    torch.set_num_threads(1)  # the machine's cores are shared; one thread is faster here
    train = corpus["train"]
    test = corpus["test"]
    fgd = FGD.train(train, steps=250)
    assert fgd.distance(test, test) == pytest.approx(0.0, abs=1e-6)
    frozen = [s.copy(joints=np.repeat(s.joints[:1], s.num_frames, 0)) for s in test]
    real = fgd.distance(corpus["dev"], test)
    assert fgd.distance(frozen, test) > real  # a still pose is farther than other real signing
    path = tmp_path / "fgd.pt"
    fgd.save(path)
    again = FGD.cached(train, path, steps=250)
    assert again.data_fingerprint == fgd.data_fingerprint
    assert again.distance(frozen, test) == pytest.approx(fgd.distance(frozen, test), rel=1e-5)


def test_retrieval_back_translation(corpus: data.Corpus) -> None:
    train = corpus["train"]
    bt = RetrievalBackTranslator(train)
    # real training poses translate back to their own sentence
    for s in train[:4]:
        assert bt.translate(s, s.meta["language"]) == s.text
    scores = bt.score(train[:4], [s.text for s in train[:4]], [s.meta["language"]] * 4)
    assert scores["bleu4"] == pytest.approx(100.0) and scores["rouge_l"] == pytest.approx(100.0)
    test = corpus["test"]
    scores = bt.score(test, [s.text for s in test], [s.meta["language"] for s in test])
    assert 0.0 <= scores["bleu4"] < scores["bleu1"] < 60.0  # unseen sentences: weak overlap
