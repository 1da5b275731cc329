"""The near-duplicate pass with a bounded number of compared neighbours (docs/frames.md).

Each property is checked from the decision alone, against SSIM computed here, so the tests
would catch a pass that compared too few, too many or the wrong neighbours.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from labglass_is import imagehash
from labglass_is.frames import analysis
from labglass_is.frames.dedup import appearance, remove_near_duplicates

MIN_SSIM = 0.9
MAX_HAMMING = 8


def _scene(seed: int, n_bases: int, n: int) -> tuple[np.ndarray, np.ndarray, list[np.ndarray]]:
    """``n`` noisy views of ``n_bases`` smooth pictures (a still camera over a few states):
    many pairs within the pHash gate, SSIM on both sides of the threshold."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:48, 0:64]
    bases = []
    for _ in range(n_bases):
        f = rng.uniform(0.05, 0.3, 4)
        img = 128 + 60 * np.sin(f[0] * xx + f[1] * yy) + 40 * np.cos(f[2] * xx - f[3] * yy)
        bases.append(img)
    thumbs, hashes = [], []
    for k in range(n):
        noise = rng.uniform(1, 14)
        img = bases[k % n_bases] + rng.normal(0, noise, (48, 64))
        t = np.clip(img, 0, 255).astype(np.uint8)
        thumbs.append(t)
        hashes.append(imagehash.phash(t))
    sharp = rng.uniform(0, 1, n)
    return np.array(hashes, dtype=np.uint64), sharp, thumbs


def _order(sharp: np.ndarray) -> list[int]:
    return sorted(range(len(sharp)), key=lambda k: (-float(sharp[k]), k))


def _alike_rank(i: int, cands: list[int], hashes, look) -> list[int]:
    """The candidates of ``i`` in the documented visiting order."""

    def key(j: int) -> tuple[float, int, int]:
        d = look[j] - look[i]
        return (float(np.dot(d, d)), imagehash.hamming(int(hashes[i]), int(hashes[j])), j)

    return sorted(cands, key=key)


@pytest.mark.parametrize("neighbours", [1, 3, 8])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_each_kept_frame_differs_from_the_neighbours_it_was_compared_with(
    seed: int, neighbours: int
) -> None:
    hashes, sharp, thumbs = _scene(seed, n_bases=4, n=40)
    dec = remove_near_duplicates(
        hashes, sharp, thumbs, max_hamming=MAX_HAMMING, min_ssim=MIN_SSIM, neighbours=neighbours
    )
    look = appearance(thumbs)
    order = _order(sharp)
    position = {k: p for p, k in enumerate(order)}
    kept = set(np.flatnonzero(dec.keep).tolist())
    for i in kept:
        # kept frames earlier in the order are exactly those that were kept when i was visited
        before = [
            j for j in kept
            if position[j] < position[i]
            and imagehash.hamming(int(hashes[i]), int(hashes[j])) <= MAX_HAMMING
        ]  # fmt: skip
        for j in _alike_rank(i, before, hashes, look)[:neighbours]:
            assert analysis.ssim(thumbs[i], thumbs[j]) < MIN_SSIM, (i, j)
    for i, j in dec.duplicate_of.items():
        assert j in kept and position[j] < position[i]
        s = analysis.ssim(thumbs[i], thumbs[j])
        assert s >= MIN_SSIM and abs(s - dec.ssim_of[i]) < 1e-4
        assert imagehash.hamming(int(hashes[i]), int(hashes[j])) <= MAX_HAMMING


@given(seed=st.integers(0, 10_000), n=st.integers(1, 30), bases=st.integers(1, 5))
@settings(max_examples=25, deadline=None)
def test_unbounded_pass_leaves_no_confirmed_pair(seed: int, n: int, bases: int) -> None:
    hashes, sharp, thumbs = _scene(seed, n_bases=bases, n=n)
    dec = remove_near_duplicates(
        hashes, sharp, thumbs, max_hamming=MAX_HAMMING, min_ssim=MIN_SSIM, neighbours=0
    )
    kept = np.flatnonzero(dec.keep).tolist()
    for a in range(len(kept)):
        for b in range(a + 1, len(kept)):
            i, j = kept[a], kept[b]
            if imagehash.hamming(int(hashes[i]), int(hashes[j])) <= MAX_HAMMING:
                assert analysis.ssim(thumbs[i], thumbs[j]) < MIN_SSIM, (i, j)
    assert dec.keep.sum() + len(dec.duplicate_of) == n


def test_the_bound_caps_the_comparisons() -> None:
    """A still camera: every frame is a candidate of every kept frame. Unbounded, the pass
    compares about one pair per two kept frames; bounded, at most ``neighbours`` per frame."""
    hashes, sharp, thumbs = _scene(3, n_bases=1, n=120)
    counts = {}
    for neighbours in (0, 4):
        known: dict[tuple[int, int], float | None] = {}
        dec = remove_near_duplicates(
            hashes, sharp, thumbs, max_hamming=64, min_ssim=0.99, neighbours=neighbours,
            known_ssim=known,
        )  # fmt: skip
        counts[neighbours] = (len(known), int(dec.keep.sum()))
    (pairs_all, kept_all), (pairs_4, _) = counts[0], counts[4]
    assert pairs_4 <= 4 * len(hashes)
    assert pairs_all >= kept_all * (kept_all - 1) // 2  # every kept pair was compared
    assert pairs_all > 2 * pairs_4


def test_an_exact_repeat_is_found_first_among_many_equal_hashes() -> None:
    """The case pHash order alone got wrong: dozens of frames share one hash, and the
    repeat of a frame must still be among the few compared (ranked by appearance)."""
    hashes, sharp, thumbs = _scene(5, n_bases=1, n=60)
    # a copy of frame 7, blunter than every other frame so it is visited last
    thumbs = [*thumbs, thumbs[7].copy()]
    hashes = np.append(hashes, hashes[7])
    sharp = np.append(sharp, -1.0)
    dec = remove_near_duplicates(
        hashes, sharp, thumbs, max_hamming=MAX_HAMMING, min_ssim=0.999, neighbours=1
    )
    last = len(thumbs) - 1
    assert dec.keep[:last].all()  # no two noisy views agree to 0.999
    assert not dec.keep[last] and dec.duplicate_of[last] == 7 and dec.ssim_of[last] == 1.0


def _groups(seed: int, sizes: list[int]) -> tuple[np.ndarray, np.ndarray, list[np.ndarray], list]:
    """Videos in a row: each its own few pictures, some shared with the video before it."""
    hashes, sharp, thumbs, bounds = [], [], [], []
    for g, n in enumerate(sizes):
        # every other video reuses its predecessor's seed: its frames come close to that one's
        h, s, t = _scene(seed + g - (g % 2), n_bases=2, n=n)
        start = sum(len(x) for x in thumbs)
        hashes.append(h)
        sharp.append(s)
        thumbs.append(t)
        bounds.append((start, start + n))
    flat = [t for ts in thumbs for t in ts]
    return np.concatenate(hashes), np.concatenate(sharp), flat, bounds


@given(
    seed=st.integers(0, 10_000),
    sizes=st.lists(st.integers(0, 8), min_size=1, max_size=5),
    neighbours=st.sampled_from([0, 2, 8]),
)
@settings(max_examples=30, deadline=None)
def test_a_group_apart_from_the_others_is_decided_alone_as_with_everything(
    seed: int, sizes: list[int], neighbours: int
) -> None:
    from labglass_is.frames.dedup import groups_apart

    hashes, sharp, thumbs, bounds = _groups(seed, sizes)
    kw = {"max_hamming": MAX_HAMMING, "min_ssim": MIN_SSIM, "neighbours": neighbours}
    apart = groups_apart(hashes, bounds, MAX_HAMMING)
    for g, (a, b) in enumerate(bounds):  # against the definition, pair by pair
        close = any(
            imagehash.hamming(int(hashes[i]), int(hashes[j])) <= MAX_HAMMING
            for i in range(a, b)
            for j in range(len(hashes))
            if not a <= j < b
        )
        assert apart[g] is (not close), g
    everything = remove_near_duplicates(hashes, sharp, thumbs, **kw)
    for g, (a, b) in enumerate(bounds):
        if not apart[g]:
            continue
        alone = remove_near_duplicates(hashes, sharp, thumbs, subset=range(a, b), **kw)
        assert not alone.keep[:a].any() and not alone.keep[b:].any()
        assert np.array_equal(alone.keep[a:b], everything.keep[a:b])
        ours = {i: j for i, j in everything.duplicate_of.items() if a <= i < b}
        assert alone.duplicate_of == ours
        assert alone.ssim_of == {i: everything.ssim_of[i] for i in ours}
    # the groups that are not apart, decided together, are what everything decides for them
    rest = [k for g, (a, b) in enumerate(bounds) if not apart[g] for k in range(a, b)]
    together = remove_near_duplicates(hashes, sharp, thumbs, subset=rest, **kw)
    assert np.array_equal(together.keep[rest], everything.keep[rest])
