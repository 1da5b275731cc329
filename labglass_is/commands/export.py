"""``labglass export``: a trained checkpoint to ONNX, checked against torch with onnxruntime."""

from __future__ import annotations

import argparse


def register(sub) -> None:
    p = sub.add_parser(
        "export",
        help="export a checkpoint to ONNX (needs the onnx extra)",
        description="Export a checkpoint of `labglass train` to ONNX with dynamic batch, height "
        "and width (multiples of 32), then check that onnxruntime gives torch's outputs on random "
        "inputs at --imgsz and at a second size (exit 1 on a mismatch).",
    )
    p.add_argument("--weights", required=True, help="checkpoint (best.pt / last.pt)")
    p.add_argument("--out", required=True, help="ONNX file to write")
    p.add_argument(
        "--imgsz", type=int, nargs="+", default=[640], help="H [W] to trace at (default 640)"
    )
    p.add_argument(
        "--static-hw", action="store_true", help="fix height and width to --imgsz in the graph"
    )
    p.add_argument("--opset", type=int, default=17, help="ONNX opset (default 17)")
    p.add_argument("--no-check", action="store_true", help="skip the onnxruntime parity check")
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    from ._output import refuse_overwriting_inputs

    refuse_overwriting_inputs(args, [args.weights], outputs=("out",))  # before torch's import
    import torch

    from ..errors import LabglassError
    from ..models.checkpoint import load_model
    from ..models.export import check_parity, export_onnx

    if len(args.imgsz) not in (1, 2) or any(v % 32 or v < 32 for v in args.imgsz):
        raise LabglassError("--imgsz takes H or H W, multiples of 32", record="--imgsz")
    hw = (args.imgsz[0], args.imgsz[-1])
    model, _, _ = load_model(args.weights)
    dynamic = not args.static_hw
    path = export_onnx(model, args.out, hw, opset=args.opset, dynamic_hw=dynamic)
    axes = "dynamic batch, height and width" if dynamic else "dynamic batch"
    print(f"exported {args.weights} -> {path} (traced at 1x3x{hw[0]}x{hw[1]}, {axes})")
    if args.no_check:
        return 0
    # A second, different size shows that the graph did not keep the traced one.
    sizes = [hw, (hw[0] + 64, hw[1] + 32)] if dynamic else [hw]
    g = torch.Generator().manual_seed(0)
    ok = True
    for size in sizes:
        rep = check_parity(model, path, torch.rand(1, 3, *size, generator=g))
        print(
            f"onnxruntime parity at {size[0]}x{size[1]}: max |diff| detections "
            f"{rep.max_abs_detections:.2e}, protos {rep.max_abs_protos:.2e} -> "
            f"{'ok' if rep.ok else 'MISMATCH'}"
        )
        ok = ok and rep.ok
    return 0 if ok else 1
