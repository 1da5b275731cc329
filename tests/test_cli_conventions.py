"""The command line follows one set of conventions, and stays cheap to start."""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time

import pytest

from labglass_is.cli import build_parser
from labglass_is.frames.config import FrameFilterConfig, settings_flags

HEAVY = ("numpy", "cv2", "torch", "pycocotools", "matplotlib", "pandas", "rerun", "skimage")


def _leaf_parsers(
    parser: argparse.ArgumentParser, prefix: str = ""
) -> list[tuple[str, argparse.ArgumentParser]]:
    subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    if not subs:
        return [(prefix.strip(), parser)]
    out = []
    for action in subs:
        for name, child in action.choices.items():
            out += _leaf_parsers(child, f"{prefix} {name}")
    return out


LEAVES = _leaf_parsers(build_parser())


def test_building_the_parser_imports_no_heavy_library():
    code = (
        "import sys, labglass_is.cli as c; c.build_parser(); "
        f"print([m for m in {HEAVY!r} if m in sys.modules])"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_help_is_fast():
    # the interpreter's own start is part of what a user waits for; measured, best of 3
    best = float("inf")
    for _ in range(3):
        t0 = time.perf_counter()
        subprocess.run(
            [sys.executable, "-m", "labglass_is", "--help"], capture_output=True, check=True
        )
        best = min(best, time.perf_counter() - t0)
    assert best < 1.0, f"labglass --help took {best:.2f} s"


@pytest.mark.parametrize("name,parser", LEAVES, ids=[n for n, _ in LEAVES])
def test_json_prints_and_report_writes(name, parser):
    """``--json`` is a switch (print JSON on stdout); a file path is always ``--report PATH``."""
    by_flag = {s: a for a in parser._actions for s in a.option_strings}
    if "--json" in by_flag:
        assert by_flag["--json"].nargs == 0, f"labglass {name}: --json must take no value"
    if "--report" in by_flag:
        assert by_flag["--report"].nargs is None and by_flag["--report"].type is not None
    if "--progress" in by_flag or "--no-progress" in by_flag:
        assert "--quiet" in by_flag, f"labglass {name}: progress switches come with --quiet"


@pytest.mark.parametrize("name,parser", LEAVES, ids=[n for n, _ in LEAVES])
def test_every_command_describes_itself(name, parser):
    assert parser.description, f"labglass {name} has no description"


@pytest.mark.parametrize("name, parser", LEAVES, ids=[n for n, _ in LEAVES])
def test_no_flag_states_its_default_twice(name, parser):
    doubled = [
        a.option_strings or a.dest
        for a in parser._actions
        if a.help and a.help.count("(default:") > 1
    ]
    assert not doubled, f"labglass {name}: {doubled}"


def test_frames_flags_come_from_the_settings():
    parser = dict(LEAVES)["frames"]
    ns = parser.parse_args(["v.mp4", "--out", "o"])
    assert FrameFilterConfig(**{s.field: getattr(ns, s.field) for s in settings_flags()}) == (
        FrameFilterConfig()
    )
    ns = parser.parse_args(["v.mp4", "--out", "o", "--gate", "phash", "--dup-ssim", "0.8"])
    assert ns.gate == "phash" and ns.dup_ssim == 0.8
    assert {s.field for s in settings_flags()} == set(FrameFilterConfig.__dataclass_fields__)


def test_report_flag_writes_the_printed_json(tmp_path, run_cli):
    from conftest import fixture_path

    src = fixture_path("labelme_instance_seg", "data_annotated")
    report = tmp_path / "r.json"
    code, out, _ = run_cli(
        "convert",
        src,
        tmp_path / "o.json",
        "--to",
        "coco",
        "--keep-categories",
        "--json",
        "--report",
        report,
    )
    assert code == 0
    printed, saved = json.loads(out), json.loads(report.read_text())
    assert printed["instances"] == saved["instances"] == 12


def test_package_exports_resolve_lazily():
    code = (
        "import sys, labglass_is as lg; before = [m for m in "
        f"{HEAVY!r} if m in sys.modules]; "
        "names = [n for n in lg.__all__ if n != '__version__']; "
        "objs = [getattr(lg, n) for n in names]; "
        "print(before, all(callable(o) for o in objs), sorted(names))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == (
        "[] True ['Dataset', 'boundary_f_score', 'convert', 'evaluate', 'read_dataset', "
        "'split_dataset', 'triangulate_rays', 'write_dataset']"
    )


def test_ablation_default_configs_are_all_configs():
    from labglass_is.bench.ablation import ALL_CONFIGS

    ns = dict(LEAVES)["bench ablation"].parse_args(["--data", "d"])
    assert tuple(ns.configs.split(",")) == ALL_CONFIGS


def test_ablation_defaults_to_three_seeds_in_the_command_and_the_api():
    """Table II is read against seed noise: by default every configuration trains 3 seeds."""
    from labglass_is.bench.ablation import AblationConfig

    ns = dict(LEAVES)["bench ablation"].parse_args(["--data", "d"])
    assert ns.seeds == "0,1,2"
    assert AblationConfig(data="d").seeds == [0, 1, 2]


def test_an_output_path_that_is_an_input_is_refused_before_reading(tmp_path, run_cli):
    from conftest import fixture_path

    d = fixture_path("coco_val2014_100")
    gt = tmp_path / "gt.json"
    gt.write_bytes((d / "instances_val2014_100.json").read_bytes())
    before = gt.read_bytes()
    pred = d / "instances_val2014_fakesegm100_results.json"
    for argv in (
        ["eval", "--gt", gt, "--pred", pred, "--report", gt],
        ["validate", gt, "--report", gt],
        ["qa", gt, "--out", gt, "--quiet"],
    ):
        code, out, err = run_cli(*argv)
        assert code == 1 and "would overwrite an input file" in err, (argv, err)
        assert gt.read_bytes() == before


def test_running_a_command_imports_only_its_own_module():
    import subprocess
    import sys

    code = (
        "import sys, labglass_is.cli as c\n"
        "try:\n    c.main(['eval', '--help'])\nexcept SystemExit:\n    pass\n"
        "print(sorted(m for m in sys.modules if m.startswith('labglass_is.commands.')))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    loaded = out.stdout.strip().splitlines()[-1]
    assert "labglass_is.commands.eval" in loaded and "labglass_is.commands.bench" not in loaded


def test_eval_of_the_coco_fixture_imports_neither_torch_nor_opencv():
    from conftest import fixture_path

    gt = fixture_path("coco_val2014_100", "instances_val2014_100.json")
    res = fixture_path("coco_val2014_100", "instances_val2014_fakesegm100_results.json")
    code = (
        "import sys, labglass_is.cli as c\n"
        f"rc = c.main(['eval', '--gt', {str(gt)!r}, '--pred', {str(res)!r}, '--quiet'])\n"
        "heavy = ('torch', 'cv2', 'matplotlib', 'skimage')\n"
        "print(rc, sorted(m for m in heavy if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip().splitlines()[-1] == "0 []"
