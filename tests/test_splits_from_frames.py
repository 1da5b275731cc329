"""The demo's path end to end: extract frames from videos, build a dataset from the manifest,
split by scene and by cluster, audit the splits on the written frames, write the card."""

from __future__ import annotations

from pathlib import Path

from labglass_is.dataset import Instance
from labglass_is.frames import (
    FrameFilterConfig,
    ManifestEntry,
    dataset_from_manifest,
    extract_frames,
    read_manifest,
)
from labglass_is.frames.synthetic import make_redundancy_video
from labglass_is.splits import audit_leaks, split_dataset, write_split
from labglass_is.stats import write_dataset_card


def test_frames_to_split_to_card(tmp_path: Path) -> None:
    videos = []
    for k in range(4):
        p = tmp_path / f"scene{k // 2}_take{k % 2}.avi"
        # Takes of one scene share the seed: the same views, so they are near-duplicates.
        make_redundancy_video(p, n_views=8, size=(160, 120), step=40 + 10 * (k // 2), seed=k // 2)
        videos.append(p)
    out = tmp_path / "frames"
    report = extract_frames(videos, out, FrameFilterConfig(min_interval_s=0), progress=False)
    entries = read_manifest(out)
    assert report.kept == len(entries) > 0
    # The second take of each scene repeats the first: the global pass removes it all.
    assert report.dropped["duplicate"] > 0

    def gt(e: ManifestEntry) -> list[Instance]:
        cat = 13 if e.frame_index % 3 == 0 else 7  # glass_rod or beaker
        return [Instance(category_id=cat, polygons=[[[10, 10], [40, 10], [40, 60]]])]

    ds = dataset_from_manifest(entries, instances_for=gt, scene_of=lambda vid: vid.split("_")[0])
    assert {img.provenance.scene_id for img in ds.images} <= {"scene0", "scene1"}
    by_scene = split_dataset(ds, ratios=(0.5, 0.5), group_by="scene", seed=0)
    assert audit_leaks(by_scene.splits, out, threshold=6, group_by="scene") == []
    by_cluster = split_dataset(ds, ratios=(0.7, 0.1, 0.2), group_by="cluster", seed=0)
    # Clusters are the near-duplicate groups of the frame filter: a cluster split holds up
    # against the cluster audit and against a looser hash audit than the one that made them.
    assert audit_leaks(by_cluster.splits, out, threshold=4, group_by="cluster") == []
    write_split(by_cluster, tmp_path / "splits")
    card = write_dataset_card(by_cluster.splits, tmp_path / "card")
    assert "## Split balance" in card.read_text()


def test_cli_splits_unannotated_frames_by_cluster(tmp_path: Path, run_cli) -> None:
    video = tmp_path / "take.avi"
    make_redundancy_video(video, n_views=16, size=(160, 120), step=40, seed=3)
    code, _, err = run_cli(
        "frames", video, "--out", tmp_path / "f", "--min-interval", "0", "--quiet"
    )
    assert code == 0, err
    code, out, err = run_cli(
        "split",
        tmp_path / "f",
        "--out",
        tmp_path / "s",
        "--group-by",
        "cluster",
        "--ratios",
        "0.5",
        "0.5",
    )
    # The frames' own folder is the image root, so the pHash audit runs on the written frames.
    assert code == 0, err
    assert "leak audit: no leaks found" in out and "skipped" not in err
    code, out, _ = run_cli(
        "split", "--audit", tmp_path / "s", "--images", tmp_path / "f", "--group-by", "cluster"
    )
    assert code == 0 and "no leaks found" in out
