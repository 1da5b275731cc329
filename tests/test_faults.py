"""Faults while writing: kill -9 mid-way, a full disk, workers outliving their parent.

A killed folder conversion leaves no half dataset and a rerun gives the uninterrupted bytes; a
killed ``frames --workers 2`` leaves no worker alive and resumes to the uninterrupted result; a
full disk is one line, exit 1, and nothing half-written. The kill tests run the real command
in a subprocess and SIGKILL it once its temporary sibling folder (or its workers) exist.
"""

from __future__ import annotations

import errno
import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import cv2
import numpy as np
import pytest

from labglass_is.atomic import atomic_dir, remove_stale_siblings

N_IMAGES = 400  # enough that the kill lands while the folder is being written


def make_coco(root: Path, n: int = N_IMAGES, side: int = 48) -> Path:
    """A COCO file with ``n`` small PNG images, one square instance each."""
    images_dir = root / "images"
    images_dir.mkdir(parents=True)
    images, anns = [], []
    rng = np.random.default_rng(0)
    for k in range(1, n + 1):
        pixels = rng.integers(0, 255, (side, side, 3), dtype=np.uint8)
        cv2.imwrite(str(images_dir / f"im{k:04d}.png"), pixels)
        images.append({"id": k, "file_name": f"im{k:04d}.png", "width": side, "height": side})
        x = float(k % 20)
        poly = [x, 4.0, x + 20.0, 4.0, x + 20.0, 30.0, x, 30.0]
        anns.append(
            {
                "id": k,
                "image_id": k,
                "category_id": 1,
                "segmentation": [poly],
                "area": 520.0,
                "bbox": [x, 4.0, 20.0, 26.0],
                "iscrowd": 0,
            }
        )
    doc = {"images": images, "annotations": anns, "categories": [{"id": 1, "name": "beaker"}]}
    path = root / "gt.json"
    path.write_text(json.dumps(doc))
    return path


def labglass(*args: object) -> list[str]:
    return [sys.executable, "-m", "labglass_is", *(str(a) for a in args)]


def tree(folder: Path) -> dict[str, bytes]:
    """Every file under ``folder`` (relative path -> bytes; a symlink -> its target)."""
    out: dict[str, bytes] = {}
    for p in sorted(folder.rglob("*")):
        rel = p.relative_to(folder).as_posix()
        if p.is_symlink():
            out[rel] = os.readlink(p).encode()
        elif p.is_file():
            out[rel] = p.read_bytes()
    return out


def kill_when(proc: subprocess.Popen, ready: Callable[[], bool], timeout: float = 30.0) -> None:
    """SIGKILL ``proc`` as soon as ``ready()``; fail if it ended first (the kill must land
    mid-way for the test to mean anything)."""
    deadline = time.monotonic() + timeout
    while not ready():
        if proc.poll() is not None:
            pytest.fail(f"the command ended (rc {proc.returncode}) before the kill could land")
        if time.monotonic() > deadline:
            proc.kill()
            pytest.fail("the command never reached the point to kill it at")
        time.sleep(0.002)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=10)


def partials(target: Path) -> list[Path]:
    return sorted(target.parent.glob(f".{target.name}.partial-*"))


@pytest.fixture(scope="module")
def coco(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return make_coco(tmp_path_factory.mktemp("src"))


@pytest.mark.parametrize("fmt", ["yolo_seg", "labelme"])
def test_kill_during_folder_conversion_leaves_nothing_and_rerun_matches(
    coco: Path, tmp_path: Path, fmt: str
) -> None:
    args = ("--from", "coco", "--to", fmt, "--keep-categories", "--images", coco.parent / "images")
    ref = tmp_path / "ref" / "out"
    done = subprocess.run(labglass("convert", coco, ref, *args), capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    target = tmp_path / "run" / "out"
    target.parent.mkdir()
    proc = subprocess.Popen(
        labglass("convert", coco, target, *args), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE
    )

    def half_written() -> bool:
        found = partials(target)
        return bool(found) and sum(1 for p in found[0].rglob("*") if p.is_file()) >= 20

    kill_when(proc, half_written)
    assert not target.exists()  # no half dataset where the user looks
    assert partials(target)  # the killed run's scratch folder, hidden
    again = subprocess.run(labglass("convert", coco, target, *args), capture_output=True, text=True)
    assert again.returncode == 0, again.stderr
    assert not partials(target)  # the stale sibling of the killed run is gone
    assert [p.name for p in target.parent.iterdir()] == ["out"]
    assert tree(target) == tree(ref)
    assert len(tree(target)) == (2 * N_IMAGES + 2 if fmt == "yolo_seg" else N_IMAGES)


def test_atomic_dir_keeps_the_old_content_until_the_new_is_complete(tmp_path: Path) -> None:
    target = tmp_path / "out"
    target.mkdir()
    (target / "old.txt").write_text("old")
    with pytest.raises(RuntimeError), atomic_dir(target, overwrite=True) as tmp:
        (tmp / "new.txt").write_text("half")
        raise RuntimeError("writer failed")
    assert tree(target) == {"old.txt": b"old"} and not partials(target)
    with atomic_dir(target, overwrite=True) as tmp:
        (tmp / "new.txt").write_text("new")
    assert tree(target) == {"new.txt": b"new"}
    assert [p.name for p in tmp_path.iterdir()] == ["out"]


def test_stale_siblings_of_a_live_process_are_left_alone(tmp_path: Path) -> None:
    target = tmp_path / "out"
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    stale = tmp_path / f".out.partial-{dead.pid}-x"
    live = tmp_path / f".out.partial-{os.getppid()}-y"
    other = tmp_path / f".other.partial-{dead.pid}-z"
    for p in (stale, live, other):
        p.mkdir()
    assert remove_stale_siblings(target) == [stale]
    assert live.is_dir() and other.is_dir()


# -- frames: workers die with their parent ---------------------------------------------------


def _children(pid: int) -> list[int]:
    """Every descendant of ``pid`` (psutil when installed, else /proc)."""
    try:
        import psutil
    except ImportError:
        psutil = None
    if psutil is not None:
        try:
            return [c.pid for c in psutil.Process(pid).children(recursive=True)]
        except psutil.NoSuchProcess:
            return []
    parents: dict[int, int] = {}
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                stat = (d / "stat").read_text()
            except OSError:
                continue
            parents[int(d.name)] = int(stat.rsplit(")", 1)[1].split()[1])
    found, todo = [], [pid]
    while todo:
        p = todo.pop()
        kids = [c for c, pp in parents.items() if pp == p]
        found += kids
        todo += kids
    return found


def _alive(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return False
        return True
    return stat.rsplit(")", 1)[1].split()[0] != "Z"  # a zombie is dead, only not yet reaped


@pytest.fixture(scope="module")
def videos(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    from labglass_is.frames.synthetic import make_redundancy_video

    d = tmp_path_factory.mktemp("videos")
    out = []
    for seed in (1, 2):
        p = d / f"v{seed}.avi"
        make_redundancy_video(p, n_views=60, seed=seed, size=(320, 240), step=40)
        out.append(p)
    return out


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="needs /proc to watch processes")
def test_kill_of_frames_leaves_no_worker_and_rerun_resumes(
    videos: list[Path], tmp_path: Path
) -> None:
    flags = ("--min-interval", "0", "--workers", "2", "--quiet")
    ref = tmp_path / "ref"
    done = subprocess.run(labglass("frames", *videos, "--out", ref, *flags), capture_output=True)
    assert done.returncode == 0, done.stderr
    out = tmp_path / "out"
    proc = subprocess.Popen(
        labglass("frames", *videos, "--out", out, *flags),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    seen: list[int] = []

    def workers_writing() -> bool:
        seen[:] = _children(proc.pid)
        images = out / "images"
        return len(seen) >= 3 and images.is_dir() and any(images.glob("*.jpg"))

    kill_when(proc, workers_writing, timeout=60)
    deadline = time.monotonic() + 5
    while any(_alive(p) for p in seen) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not [p for p in seen if _alive(p)], "worker processes outlived their parent"
    assert not (out / "manifest.jsonl").exists()  # it was killed mid-way, not at the end
    again = subprocess.run(labglass("frames", *videos, "--out", out, *flags), capture_output=True)
    assert again.returncode == 0, again.stderr
    assert (out / "manifest.jsonl").read_bytes() == (ref / "manifest.jsonl").read_bytes()
    assert tree(out / "images") == tree(ref / "images")


# -- bench run: killed, then resumed ---------------------------------------------------------


def test_kill_of_bench_run_then_resume_gives_the_uninterrupted_record(
    tmp_path: Path, run_cli
) -> None:
    from labglass_is import masks as mask_ops
    from labglass_is.bench.records import read_record
    from labglass_is.bench.runner import partial_path_for, predictions_path_for
    from labglass_is.bench.tiny import make_tiny_split
    from labglass_is.io.coco import read_coco

    gt, images = make_tiny_split(tmp_path / "split", n_images=150, seed=3)
    results = []
    for img in read_coco(gt).images:
        for inst in img.instances:
            m = np.roll(inst.mask(img.height, img.width), 1, axis=1)
            rle = mask_ops.mask_to_rle(m)
            results.append({"image_id": img.id, "category_id": inst.category_id,
                            "segmentation": rle, "score": 0.9})  # fmt: skip
    res = tmp_path / "res.json"
    res.write_text(json.dumps(results))

    def bench(out: Path) -> list[object]:
        return ["bench", "run", "--adapter", "coco-results", "--weights", res,
                "--data", gt, "--images", images, "--out", out, "--quiet"]  # fmt: skip

    ref = tmp_path / "ref" / "rec.json"
    code, _, err = run_cli(*bench(ref))  # in-process: the uninterrupted reference
    assert code == 0, err
    out = tmp_path / "run" / "rec.json"
    partial = partial_path_for(out)
    proc = subprocess.Popen(
        labglass(*bench(out)), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )

    def some_images_done() -> bool:
        return partial.exists() and partial.read_bytes().count(b"\n") >= 30

    kill_when(proc, some_images_done)
    assert not out.exists() and partial.exists()
    code, _, err = run_cli(*bench(out))
    assert code == 0, err
    a, b = read_record(out), read_record(ref)
    for rec in (a, b):  # the one difference: where each run's predictions file lies
        rec["metrics"]["validation"].pop("source")
    for key in ("headline", "metrics", "data", "evaluation", "adapter", "model"):
        assert a[key] == b[key], key
    assert a["predictions"]["n"] == b["predictions"]["n"]
    assert predictions_path_for(out).read_bytes() == predictions_path_for(ref).read_bytes()
    assert not partial.exists()


# -- a full disk ---------------------------------------------------------------------------


@pytest.fixture
def tiny_disk(tmp_path: Path) -> Iterator[Path]:
    """A 256 KiB tmpfs (real ENOSPC); skipped where mounting is not permitted."""
    mnt = tmp_path / "disk"
    mnt.mkdir()
    if sys.platform != "linux" or os.geteuid() != 0:
        pytest.skip("mounting a tmpfs needs root on Linux")
    r = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", "size=256k", "tmpfs", str(mnt)], capture_output=True
    )
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {r.stderr.decode().strip()}")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", "-l", str(mnt)], capture_output=True)


def _one_error_line(err: str, *words: str) -> None:
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    assert lines[0].startswith("labglass ") and ": error: " in lines[0], err
    for w in words:
        assert w in lines[0], (w, err)


def test_full_disk_during_yolo_export_is_one_line_and_leaves_nothing(
    coco: Path, tiny_disk: Path
) -> None:
    target = tiny_disk / "yolo"
    images = ("--images", coco.parent / "images")
    r = subprocess.run(
        labglass("convert", coco, target, "--to", "yolo_seg", "--keep-categories", *images),
        capture_output=True,
        text=True,
    )
    assert r.returncode == 1
    _one_error_line(r.stderr, str(target), "No space left on device")
    assert list(tiny_disk.iterdir()) == []  # no half dataset, no .partial, no .jpg.tmp


def test_full_disk_during_the_dataset_card_leaves_no_plots_without_card(
    coco: Path, tiny_disk: Path, tmp_path: Path
) -> None:
    # fill the disk but for a few KiB: the plots of the card no longer fit
    (tiny_disk / "ballast").write_bytes(b"\0" * (256 - 24) * 1024)
    target = tiny_disk / "card"
    r = subprocess.run(labglass("stats", coco, "--out", target), capture_output=True, text=True)
    assert r.returncode == 1
    _one_error_line(r.stderr, str(target), "No space left on device")
    assert [p.name for p in tiny_disk.iterdir()] == ["ballast"]


def test_full_disk_during_frames_is_one_line_without_stray_temp_files(
    videos: list[Path], tiny_disk: Path
) -> None:
    out = tiny_disk / "frames"
    r = subprocess.run(
        labglass(
            "frames", *videos, "--out", out, "--min-interval", "0", "--workers", "2", "--quiet"
        ),
        capture_output=True,
        text=True,
    )
    assert r.returncode == 1
    _one_error_line(r.stderr, str(out), "No space left on device")
    assert not [p for p in out.rglob("*") if p.name.endswith(".tmp") or ".tmp." in p.name]


def test_a_write_failure_in_the_writer_removes_the_scratch_folder(
    coco: Path, tmp_path: Path, run_cli, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The same without a tmpfs: the image copy fails with ENOSPC half-way."""
    import labglass_is.io.yolo_seg as yolo

    real, calls = yolo.shutil.copyfile, []

    def copy_then_fail(src, dst, *a, **k):
        calls.append(dst)
        if len(calls) > 5:
            raise OSError(errno.ENOSPC, "No space left on device", str(dst))
        return real(src, dst, *a, **k)

    monkeypatch.setattr(yolo.shutil, "copyfile", copy_then_fail)
    target = tmp_path / "out" / "yolo"
    code, _, err = run_cli(
        "convert", coco, target, "--to", "yolo_seg", "--keep-categories", "--images",
        coco.parent / "images",
    )  # fmt: skip
    assert code == 1
    _one_error_line(err, str(target), "No space left on device")
    assert list((tmp_path / "out").iterdir()) == []


def test_an_os_error_nobody_caught_is_one_line_naming_the_file(
    coco: Path, run_cli, monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    import labglass_is.stats

    denied = tmp_path / "locked" / "dataset_card.md"

    def write_card(*a, **k):
        raise PermissionError(errno.EACCES, "Permission denied", str(denied))

    monkeypatch.setattr(labglass_is.stats, "write_dataset_card", write_card)
    code, _, err = run_cli("stats", coco, "--out", tmp_path / "card")
    assert code == 1
    _one_error_line(err, str(denied), "Permission denied")


def test_a_split_that_cannot_be_serialised_writes_no_file(tmp_path: Path) -> None:
    """Every split file is serialised before the first is written: a non-finite vertex in the
    last split leaves no train.json behind (it used to write train.json, then raise)."""
    from labglass_is.dataset import Dataset, Image, Instance, Provenance
    from labglass_is.errors import LabglassError
    from labglass_is.splits import split_dataset, write_split
    from labglass_is.taxonomy import default_taxonomy

    tax = default_taxonomy()
    images = []
    for k in range(1, 9):
        poly = np.array([[5, 5], [30, 5], [30, 30], [5, 30]], float)
        if k == 8:
            poly[1, 0] = np.nan
        inst = Instance(category_id=tax.ids[0], polygons=[poly])
        prov = Provenance(video_id=f"v{k % 4}")
        images.append(Image(id=k, file_name=f"f{k}.png", width=40, height=40,
                            instances=[inst], provenance=prov))  # fmt: skip
    result = split_dataset(Dataset(images, tax), ratios=(0.5, 0.5), group_by="video", seed=0)
    target = tmp_path / "splits"
    target.mkdir()
    (target / "train.json").write_text("the previous split\n")
    with pytest.raises(LabglassError, match="cannot write"):
        write_split(result, target, overwrite=True)
    assert tree(target) == {"train.json": b"the previous split\n"}
    assert [p.name for p in tmp_path.iterdir()] == ["splits"]
