"""Hostile image paths and image files (issue #15): nothing outside the image root is pulled into
an output, nothing that is not an image is copied, linked or embedded, and no decompression bomb
is decoded, by any command that touches image files.

Every hostile input is generated here, in tmp_path: a "secret" PNG outside the image root (a
real image, so that only the root check can stop it), a text file named ``a.png``, and a 109 KB
PNG declaring 30000 x 30000 pixels, written chunk by chunk with zlib so that making it costs
neither time nor memory. The CLI runs in-process where memory is not the point; the bomb cases
that would exhaust memory without the guard run in a subprocess under ``RLIMIT_AS``.
"""

from __future__ import annotations

import base64
import hashlib
import io
import json
import os
import resource
import struct
import subprocess
import sys
import warnings
import zlib
from pathlib import Path

import numpy as np
import pytest
from PIL import Image as PILImage

from labglass_is.cli import main
from labglass_is.errors import LabglassError
from labglass_is.io import image_files
from labglass_is.io.image_files import ImageFileError, ImageTooLargeError

REPO = Path(__file__).resolve().parents[1]
ADDRESS_SPACE = 1 << 30  # 1 GiB: the bomb decodes to 0.9 GB as grey (split audit), 2.7 GB as RGB


# --------------------------------------------------------------------------- generated inputs


def _png_chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))


def bomb_png(path: Path, width: int = 30000, height: int = 30000) -> Path:
    """A 1-bit grey PNG of ``width`` x ``height`` black pixels (about 109 KB at 30000 px)."""
    row = b"\x00" * (1 + (width + 7) // 8)  # filter byte + packed pixels
    comp = zlib.compressobj(9)
    parts = [comp.compress(row * 1000) for _ in range(height // 1000)]
    parts += [comp.compress(row * (height % 1000)), comp.flush()]
    ihdr = struct.pack(">IIBBBBB", width, height, 1, 0, 0, 0, 0)
    path.write_bytes(
        b"\x89PNG\r\n\x1a\n"
        + _png_chunk(b"IHDR", ihdr)
        + _png_chunk(b"IDAT", b"".join(parts))
        + _png_chunk(b"IEND", b"")
    )
    return path


def png_bytes(
    size: tuple[int, int] = (40, 30), colour: tuple[int, int, int] = (9, 80, 200)
) -> bytes:
    buf = io.BytesIO()
    PILImage.new("RGB", size, colour).save(buf, format="PNG")
    return buf.getvalue()


@pytest.fixture(scope="module")
def bomb(tmp_path_factory) -> Path:
    return bomb_png(tmp_path_factory.mktemp("bomb") / "bomb.png")


def _coco_doc(file_names: list[str]) -> dict:
    images, anns = [], []
    for k, name in enumerate(file_names, start=1):
        images.append({"id": k, "file_name": name, "width": 40, "height": 30})
        anns.append(
            {
                "id": k,
                "image_id": k,
                "category_id": 1,
                "segmentation": [[5, 5, 30, 5, 30, 25, 5, 25]],
                "area": 500.0,
                "bbox": [5, 5, 25, 20],
                "iscrowd": 0,
            }
        )
    cats = [{"id": 1, "name": "beaker", "supercategory": "glass"}]
    return {"images": images, "annotations": anns, "categories": cats}


def _layout(tmp_path: Path) -> tuple[Path, Path, Path]:
    """(image root holding a.png, annotation folder, a secret PNG outside the root)."""
    imgs, ann, outside = tmp_path / "imgs", tmp_path / "ann", tmp_path / "outside"
    for d in (imgs, ann, outside):
        d.mkdir()
    (imgs / "a.png").write_bytes(png_bytes())
    secret = outside / "secret.png"  # noise: no near-duplicate of a.png for the split audit
    noise = np.random.default_rng(0).integers(0, 256, (30, 40, 3), dtype=np.uint8)
    PILImage.fromarray(noise).save(secret)
    return imgs, ann, secret


def _escape_name(kind: str, imgs: Path, secret: Path, base: Path) -> str:
    """The hostile image name, relative to ``base`` (the folder the annotation's names start
    from): a ``..`` escape, an absolute path, or a symlink inside ``base`` that leads out."""
    if kind == "dotdot":
        return os.path.relpath(secret, base)
    if kind == "absolute":
        return str(secret)
    link = base / "link.png"
    link.symlink_to(secret)
    return "link.png"


def _fingerprint(folder: Path) -> dict[str, str]:
    return {
        str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


def run(capsys, *args: object) -> tuple[int, str, str]:
    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


def assert_refused(code: int, err: str, *names: str) -> None:
    """Exit 1 and exactly one stderr line naming each of ``names``; no traceback."""
    lines = err.strip().splitlines()
    assert code == 1, err
    assert len(lines) == 1, err
    assert "Traceback" not in err and "DecompressionBomb" not in err
    for name in names:
        assert name in lines[0], (name, lines[0])


TARGETS = {
    "yolo_seg": ["--to", "yolo_seg"],
    "labelme": ["--to", "labelme"],
    "labelme_embed": ["--to", "labelme", "--embed-images"],
    "coco": ["--to", "coco"],
    "cvat": ["--to", "cvat"],
}


def _dst(tmp_path: Path, target: str) -> Path:
    return tmp_path / {"coco": "out.json", "cvat": "out.xml"}.get(target, "out")


# --------------------------------------------------------------------------- paths out of the root


@pytest.mark.parametrize("escape", ["dotdot", "absolute", "symlink"])
@pytest.mark.parametrize("target", list(TARGETS))
def test_coco_file_name_outside_the_image_root(tmp_path, capsys, escape, target) -> None:
    imgs, ann, secret = _layout(tmp_path)
    name = _escape_name(escape, imgs, secret, imgs)
    src = ann / "c.json"
    src.write_text(json.dumps(_coco_doc(["a.png", name])))
    before = _fingerprint(tmp_path)
    dst = _dst(tmp_path, target)
    args = ["convert", src, dst, *TARGETS[target], "--images", imgs, "--keep-categories"]
    code, _, err = run(capsys, *args)
    assert_refused(code, err, "c.json", "image 2", "outside the image root", "--allow-outside-root")
    assert not dst.exists() and _fingerprint(tmp_path) == before

    code, _, err = run(capsys, *args, "--allow-outside-root")
    assert code == 0, err
    if target == "yolo_seg":  # the user asked for it: the file outside is copied
        copied = dst / "images" / "train" / Path(name).name
        assert copied.read_bytes() == secret.read_bytes()


def _labelme_pointing_at(ann: Path, name: str) -> None:
    doc = {
        "version": "5.4.1",
        "flags": {},
        "shapes": [
            {"label": "beaker", "points": [[5, 5], [30, 5], [30, 25]], "shape_type": "polygon"}
        ],
        "imagePath": name,
        "imageData": None,
        "imageHeight": 30,
        "imageWidth": 40,
    }
    (ann / "a.json").write_text(json.dumps(doc))


@pytest.mark.parametrize("escape", ["dotdot", "absolute", "symlink"])
@pytest.mark.parametrize("target", ["yolo_seg", "labelme_embed"])
def test_labelme_image_path_outside_the_root(tmp_path, capsys, escape, target) -> None:
    # the file's bytes would land in the output: refused
    imgs, ann, secret = _layout(tmp_path)
    _labelme_pointing_at(ann, _escape_name(escape, imgs, secret, ann))
    before = _fingerprint(tmp_path)
    dst = _dst(tmp_path, target)
    args = ["convert", ann, dst, "--from", "labelme", *TARGETS[target], "--keep-categories"]
    code, _, err = run(capsys, *args)
    assert_refused(code, err, "a.json", "imagePath", "outside the image root")
    assert not dst.exists() and _fingerprint(tmp_path) == before

    code, _, err = run(capsys, *args, "--allow-outside-root")
    assert code == 0, err
    if target == "labelme_embed":
        (written,) = dst.rglob("*.json")  # named after the image, as for any LabelMe output
        out = json.loads(written.read_text())
        assert base64.b64decode(out["imageData"]) == secret.read_bytes()


@pytest.mark.parametrize("target", ["coco", "cvat", "labelme"])
def test_labelme_image_path_outside_the_root_is_only_named(tmp_path, capsys, target) -> None:
    # ``../images/a.jpg`` is how labelme saves a JSON kept apart from its image: an output that
    # only names the image (COCO, CVAT, a referencing LabelMe file) takes none of its bytes
    imgs, ann, secret = _layout(tmp_path)
    _labelme_pointing_at(ann, os.path.relpath(secret, ann))
    dst = _dst(tmp_path, target)
    code, _, err = run(capsys, "convert", ann, dst, *TARGETS[target], "--keep-categories")
    assert code == 0, err
    written = b"".join(p.read_bytes() for p in ([dst] if dst.is_file() else dst.rglob("*.json")))
    assert base64.b64encode(secret.read_bytes()) not in written and b"secret.png" in written


def test_labelme_image_path_outside_that_names_no_file_stays_a_missing_image(
    tmp_path, capsys
) -> None:
    # nothing can be pulled in from a path that names no file: it is the old "missing" case
    _, ann, _ = _layout(tmp_path)
    doc = {
        "shapes": [],
        "imagePath": "../../nowhere/x.png",
        "imageHeight": 30,
        "imageWidth": 40,
    }
    (ann / "a.json").write_text(json.dumps(doc))
    code, out, err = run(capsys, "convert", ann, tmp_path / "o.json", "--to", "coco")
    assert code == 0, err


def test_etc_hostname_is_refused_even_when_allowed_outside(tmp_path, capsys) -> None:
    # the tester's case: with --allow-outside-root the path is accepted, the file still is not
    target = Path("/etc/hostname")
    if not target.is_file():
        pytest.skip("no /etc/hostname on this machine")
    imgs, ann, _ = _layout(tmp_path)
    src = ann / "c.json"
    name = "../" * 12 + "etc/hostname"
    src.write_text(json.dumps(_coco_doc([name])))
    for target_args in (["--to", "yolo_seg"], ["--to", "labelme", "--embed-images"]):
        dst = tmp_path / "out"
        code, _, err = run(capsys, "convert", src, dst, *target_args, "--images", imgs)
        assert_refused(code, err, "c.json", "outside the image root")
        code, _, err = run(
            capsys, "convert", src, dst, *target_args, "--images", imgs, "--allow-outside-root"
        )
        assert_refused(code, err, "image 1", "not an image")
        assert not dst.exists()


def test_yolo_split_list_naming_a_file_outside_the_dataset(tmp_path, capsys) -> None:
    _, _, secret = _layout(tmp_path)
    yolo = tmp_path / "yolo"
    (yolo / "images" / "train").mkdir(parents=True)
    (yolo / "images" / "train" / "a.png").write_bytes(png_bytes())
    (yolo / "list.txt").write_text(f"images/train/a.png\n{secret}\n")
    (yolo / "data.yaml").write_text("names: [beaker]\ntrain: list.txt\nval: list.txt\n")
    dst = tmp_path / "o.json"
    code, _, err = run(capsys, "convert", yolo, dst, "--from", "yolo_seg", "--to", "coco")
    assert_refused(code, err, "data.yaml", "split 'train'", "outside the image root")
    assert not dst.exists()
    code, _, err = run(
        capsys, "convert", yolo, dst, "--from", "yolo_seg", "--to", "coco", "--allow-outside-root"
    )
    assert code == 0, err


def _splits(tmp_path: Path, names: list[str], folder: str = "splits") -> Path:
    d = tmp_path / folder
    d.mkdir()
    doc = _coco_doc(names)
    for split, k in (("train", 0), ("val", 1)):
        one = dict(doc, images=[doc["images"][k]], annotations=[doc["annotations"][k]])
        (d / f"{split}.json").write_text(json.dumps(one))
    return d


@pytest.mark.parametrize("escape", ["dotdot", "absolute", "symlink"])
def test_split_audit_and_validate_refuse_paths_outside_the_root(tmp_path, capsys, escape) -> None:
    imgs, ann, secret = _layout(tmp_path)
    name = _escape_name(escape, imgs, secret, imgs)
    splits = _splits(tmp_path, ["a.png", name])
    code, _, err = run(capsys, "split", "--audit", splits, "--images", imgs)
    assert_refused(code, err, "file_name", "outside the image root")
    code, out, err = run(
        capsys, "split", "--audit", splits, "--images", imgs, "--allow-outside-root"
    )
    assert code == 0, out + err

    src = ann / "c.json"
    src.write_text(json.dumps(_coco_doc(["a.png", name])))
    code, out, err = run(capsys, "validate", src, "--images", imgs)
    assert_refused(code, err, "image 2", "outside the image root")
    code, out, err = run(capsys, "validate", src, "--images", imgs, "--allow-outside-root")
    assert "outside the image root" not in out + err


def test_allowing_outside_does_not_outlive_the_command(tmp_path, capsys) -> None:
    imgs, _, secret = _layout(tmp_path)
    splits = _splits(tmp_path, ["a.png", str(secret)])
    assert run(capsys, "split", "--audit", splits, "--images", imgs, "--allow-outside-root")[0] == 0
    code, _, err = run(capsys, "split", "--audit", splits, "--images", imgs)
    assert_refused(code, err, "outside the image root")


# ----------------------------------------------------------------- files that are no images


def test_a_text_file_named_like_an_image_is_never_copied_or_embedded(tmp_path, capsys) -> None:
    imgs, ann, _ = _layout(tmp_path)
    (imgs / "a.png").write_text("root:x:0:0:root:/root:/bin/bash\n")
    src = ann / "c.json"
    src.write_text(json.dumps(_coco_doc(["a.png"])))
    for target in ("yolo_seg", "labelme_embed"):
        dst = tmp_path / "out"
        code, _, err = run(capsys, "convert", src, dst, *TARGETS[target], "--images", imgs)
        # a problem of the file itself: the line names the file and the record
        assert_refused(code, err, "imgs/a.png", "image 1 (a.png)", "not an image")
        assert not dst.exists()
    code, _, err = run(
        capsys, "split", "--audit", _splits(tmp_path, ["a.png", "a.png"]), "--images", imgs
    )
    assert_refused(code, err, "a.png", "not an image")
    code, out, _ = run(capsys, "validate", src, "--images", imgs)
    assert code == 1 and "image_unreadable" in out and "not an image" in out


@pytest.mark.parametrize(
    "payload, why",
    [(b"#!/bin/sh\necho hi\n", "not an image"), (png_bytes()[:40], "truncated or corrupt")],
)
def test_labelme_image_data_that_is_no_image_is_never_written_out(
    tmp_path, capsys, payload, why
) -> None:
    ann = tmp_path / "ann"
    ann.mkdir()
    doc = {
        "shapes": [
            {"label": "beaker", "points": [[5, 5], [30, 5], [30, 25]], "shape_type": "polygon"}
        ],
        "imagePath": "a.png",
        "imageData": base64.b64encode(payload).decode(),
        "imageHeight": 30,
        "imageWidth": 40,
    }
    (ann / "a.json").write_text(json.dumps(doc))
    dst = tmp_path / "y"
    code, _, err = run(capsys, "convert", ann, dst, "--to", "yolo_seg", "--keep-categories")
    if why == "not an image":
        assert_refused(code, err, "ann", "image 1 (a.png)", "embedded image data", why)
        assert not dst.exists()
    else:  # a PNG signature with a cut header: refused too (header unreadable)
        assert_refused(code, err, "image 1 (a.png)")
    code, _, err = run(
        capsys, "convert", ann, tmp_path / "lm", "--to", "labelme", "--keep-categories"
    )
    assert_refused(code, err, "image 1 (a.png)", "embedded image data")
    assert not (tmp_path / "lm").exists()


# --------------------------------------------------------------------------- decompression bombs


def test_the_bomb_is_small_and_declares_900_megapixels(bomb) -> None:
    assert bomb.stat().st_size < 200_000
    with pytest.raises(ImageTooLargeError, match="30000x30000 exceeds the limit"):
        image_files.probe_image_file(bomb)


def test_bomb_refused_in_process_by_every_command(tmp_path, capsys, bomb) -> None:
    imgs, ann, _ = _layout(tmp_path)
    (imgs / "b.png").write_bytes(bomb.read_bytes())
    src = ann / "c.json"
    src.write_text(json.dumps(_coco_doc(["b.png"])))
    for target in ("yolo_seg", "labelme_embed"):
        dst = tmp_path / "out"
        code, _, err = run(capsys, "convert", src, dst, *TARGETS[target], "--images", imgs)
        assert_refused(code, err, "image 1 (b.png)", "30000x30000 exceeds the limit")
        assert not dst.exists()
    code, _, err = run(
        capsys, "split", "--audit", _splits(tmp_path, ["a.png", "b.png"]), "--images", imgs
    )
    assert_refused(code, err, "b.png", "exceeds the limit")
    code, out, _ = run(capsys, "validate", src, "--images", imgs)
    assert code == 1 and "image_unreadable" in out and "exceeds the limit" in out
    # the mask-PNG reader decodes masks: a bomb mask is refused the same way
    masks = tmp_path / "masks"
    masks.mkdir()
    (masks / "x-mask.png").write_bytes(bomb.read_bytes())
    code, _, err = run(
        capsys, "convert", masks, tmp_path / "m.json", "--from", "mask_png", "--to", "coco"
    )
    assert_refused(code, err, "x-mask.png", "exceeds the limit")


def test_bomb_in_labelme_image_data_and_mask_shape(tmp_path, capsys, bomb) -> None:
    ann = tmp_path / "ann"
    ann.mkdir()
    data = base64.b64encode(bomb.read_bytes()).decode()
    doc = {
        "shapes": [
            {"label": "beaker", "points": [[5, 5], [30, 5], [30, 25]], "shape_type": "polygon"}
        ],
        "imagePath": "a.png",
        "imageData": data,
        "imageHeight": 30,
        "imageWidth": 40,
    }
    (ann / "a.json").write_text(json.dumps(doc))
    code, _, err = run(
        capsys, "convert", ann, tmp_path / "y", "--to", "yolo_seg", "--keep-categories"
    )
    assert_refused(code, err, "embedded image data", "exceeds the limit")
    doc["imageData"] = None
    doc["shapes"] = [
        {"label": "beaker", "points": [[0, 0], [9, 9]], "shape_type": "mask", "mask": data}
    ]
    (ann / "a.json").write_text(json.dumps(doc))
    code, _, err = run(
        capsys, "convert", ann, tmp_path / "c.json", "--to", "coco", "--keep-categories"
    )
    assert_refused(code, err, "a.json", "shapes[0]", "exceeds the limit")


def test_the_limit_follows_the_environment(tmp_path, capsys, monkeypatch) -> None:
    imgs, ann, _ = _layout(tmp_path)  # a.png is 40x30 = 1200 pixels
    src = ann / "c.json"
    src.write_text(json.dumps(_coco_doc(["a.png"])))
    monkeypatch.setenv("LABGLASS_MAX_IMAGE_PIXELS", "1000")
    code, _, err = run(capsys, "convert", src, tmp_path / "y", "--to", "yolo_seg", "--images", imgs)
    assert_refused(
        code, err, "40x30 exceeds the limit of 1,000 pixels", "LABGLASS_MAX_IMAGE_PIXELS"
    )
    monkeypatch.setenv("LABGLASS_MAX_IMAGE_PIXELS", "1200")
    code, _, err = run(capsys, "convert", src, tmp_path / "y", "--to", "yolo_seg", "--images", imgs)
    assert code == 0, err


def test_pillow_bomb_warning_and_error_never_escape(tmp_path, monkeypatch) -> None:
    # 12000 x 12000 = 144 MP is over Pillow's warning limit (89 MP), 20000 x 20000 over its error
    # limit; a user who raised the project's limit gets the image, and no Pillow warning
    from PIL import Image as PILImage

    pillow_limit = PILImage.MAX_IMAGE_PIXELS  # None once Ultralytics is imported: it sets that
    monkeypatch.setenv("LABGLASS_MAX_IMAGE_PIXELS", str(500_000_000))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for side in (12000, 20000):
            probe = image_files.probe_image_file(bomb_png(tmp_path / f"{side}.png", side, side))
            assert probe.size == (side, side) and probe.kind == "PNG"
    assert PILImage.MAX_IMAGE_PIXELS == pillow_limit  # Pillow's own limit is back as it was


def _under_memory_limit(*args: object) -> subprocess.CompletedProcess:
    def cap() -> None:
        resource.setrlimit(resource.RLIMIT_AS, (ADDRESS_SPACE, ADDRESS_SPACE))

    return subprocess.run(
        [sys.executable, "-m", "labglass_is", *[str(a) for a in args]],
        preexec_fn=cap,
        capture_output=True,
        text=True,
        cwd=REPO,
        timeout=120,
    )


def test_bomb_under_a_memory_limit_split_audit_and_convert(tmp_path, bomb) -> None:
    imgs, ann, secret = _layout(tmp_path)
    (imgs / "b.png").write_bytes(bomb.read_bytes())
    # the CLI itself starts under the limit, so a failure below is the bomb's, not the import's
    started = _under_memory_limit("split", "--help")
    assert started.returncode == 0, started.stderr
    (imgs / "n.png").write_bytes(secret.read_bytes())  # and audits real images under it
    fine = _under_memory_limit(
        "split", "--audit", _splits(tmp_path, ["a.png", "n.png"], "ok"), "--images", imgs
    )
    assert fine.returncode == 0, fine.stdout + fine.stderr
    splits = _splits(tmp_path, ["a.png", "b.png"])
    res = _under_memory_limit("split", "--audit", splits, "--images", imgs)
    assert_refused(res.returncode, res.stderr, "b.png", "30000x30000 exceeds the limit")
    src = ann / "c.json"
    src.write_text(json.dumps(_coco_doc(["b.png"])))
    res = _under_memory_limit("convert", src, tmp_path / "y", "--to", "yolo_seg", "--images", imgs)
    assert_refused(res.returncode, res.stderr, "imgs/b.png", "image 1", "exceeds the limit")
    assert not (tmp_path / "y").exists()


# --------------------------------------------------------------------------- the checks themselves


@pytest.mark.parametrize(
    "fmt, kind",
    [("JPEG", "JPEG"), ("PNG", "PNG"), ("BMP", "BMP"), ("TIFF", "TIFF"), ("WEBP", "WEBP")],
)
def test_every_accepted_format_is_recognised_and_decoded(fmt, kind) -> None:
    buf = io.BytesIO()
    PILImage.new("RGB", (17, 11), (10, 20, 30)).save(buf, format=fmt)
    data = buf.getvalue()
    assert image_files.image_kind(data[:16]) == kind
    probe = image_files.probe_image_bytes(data, decode=True)
    assert (probe.size, probe.kind) == ((17, 11), kind)
    assert image_files.decode_image_bytes(data).shape == (11, 17, 3)


@pytest.mark.parametrize(
    "data",
    [b"", b"GIF89a" + b"\0" * 20, b"%!PS-Adobe-3.0 EPSF", b"<svg xmlns=", b"RIFF\0\0\0\0AVI "],
)
def test_other_files_are_not_images(data) -> None:
    assert image_files.image_kind(data[:16]) is None
    with pytest.raises(ImageFileError, match="not an image") as exc:
        image_files.probe_image_bytes(data, path="x.json", record="image 1")
    assert isinstance(exc.value, LabglassError) and isinstance(exc.value, ValueError)
    assert exc.value.one_line().startswith("x.json: image 1: ")


def test_truncated_image_is_refused_when_decoded(tmp_path) -> None:
    data = png_bytes((200, 200))
    path = tmp_path / "t.png"
    path.write_bytes(data[: len(data) // 2])
    assert image_files.probe_image_file(path).size == (200, 200)  # the header is intact
    with pytest.raises(ImageFileError, match="truncated or corrupt"):
        image_files.decode_image_file(path, record="image 3")
    assert image_files.read_image_cv2(tmp_path / "missing.png", 1) is None


def test_root_check(tmp_path) -> None:
    root = tmp_path / "root"
    (root / "sub").mkdir(parents=True)
    (root / "sub" / "a.png").write_bytes(b"x")
    (tmp_path / "out.png").write_bytes(b"x")
    assert image_files.resolve_image_path(root, "sub/a.png") == root / "sub" / "a.png"
    assert image_files.resolve_image_path(root, "sub/../sub/a.png")  # stays inside
    for name in ("../out.png", str(tmp_path / "out.png")):
        with pytest.raises(ImageFileError, match="leads outside the image root"):
            image_files.resolve_image_path(root, name, annotation="a.json", record="image 1")
        assert image_files.resolve_image_path(root, name, allow_outside=True)
    (root / "sub" / "l.png").symlink_to(tmp_path / "out.png")
    with pytest.raises(ImageFileError, match="is a link to"):
        image_files.resolve_image_path(root, "sub/l.png")
    # a root that is itself reached through a symlink is compared by its real path
    (tmp_path / "alias").symlink_to(root)
    assert image_files.resolve_image_path(tmp_path / "alias", "sub/a.png")
    with image_files.outside_root_allowed():
        assert image_files.resolve_image_path(root, "../out.png")
    with pytest.raises(ImageFileError):
        image_files.resolve_image_path(root, "../out.png")


def test_frames_refuses_a_still_image_bomb(tmp_path, bomb) -> None:
    from labglass_is.frames.config import FrameFilterConfig
    from labglass_is.frames.video import process_video

    result = process_video(bomb, "bomb", tmp_path / "images", FrameFilterConfig())
    assert result.report.status == "unreadable" and "exceeds the limit" in result.report.message


def test_qa_viewer_gets_no_bomb_bytes(bomb, tmp_path) -> None:
    from labglass_is.qa.frame2d import encoded_image_bytes

    assert encoded_image_bytes(bomb) is None
    text = tmp_path / "fake.png"
    text.write_text("not a png")
    assert encoded_image_bytes(text) is None
    good = tmp_path / "ok.png"
    good.write_bytes(png_bytes())
    assert encoded_image_bytes(good) == (good.read_bytes(), "image/png")
    bmp = tmp_path / "ok.bmp"
    PILImage.new("RGB", (8, 6)).save(bmp)
    data, kind = encoded_image_bytes(bmp)
    assert kind == "image/png" and np.array(PILImage.open(io.BytesIO(data))).shape == (6, 8, 3)


def test_labpics_mask_path_outside_the_sample_folder(tmp_path, capsys) -> None:
    _, _, secret = _layout(tmp_path)  # the secret is a 40x30 PNG, as big as the image
    sample = tmp_path / "labpics" / "s1"
    sample.mkdir(parents=True)
    (sample / "Image.jpg").write_bytes(png_bytes())  # any accepted format under any name
    vessel = {
        "MaskFilePath": "/" + os.path.relpath(secret, sample),
        "VesselType_ClassNames": ["Beaker"],
    }
    (sample / "Data.json").write_text(json.dumps({"Vessels": {"1": vessel}}))
    args = ["convert", sample.parent, tmp_path / "o.json", "--from", "labpics", "--to", "coco"]
    code, _, err = run(capsys, *args, "--keep-categories")
    assert_refused(code, err, "Data.json", "Vessels['1']", "outside the image root")
    code, _, err = run(capsys, *args, "--keep-categories", "--allow-outside-root")
    assert code == 0, err
