"""``labglass export``: a trained checkpoint to ONNX, checked against torch with onnxruntime."""

from __future__ import annotations

import argparse


def register(sub) -> None:
    p = sub.add_parser(
        "export",
        help="export a checkpoint to ONNX (needs the onnx extra)",
        description="Export a checkpoint of `labglass train` to ONNX at a fixed input size with "
        "a dynamic batch, then check that onnxruntime gives torch's outputs on a random input "
        "(exit 1 on a mismatch).",
    )
    p.add_argument("--weights", required=True, help="checkpoint (best.pt / last.pt)")
    p.add_argument("--out", required=True, help="ONNX file to write")
    p.add_argument("--imgsz", type=int, nargs="+", default=[640], help="H [W] (default 640)")
    p.add_argument("--opset", type=int, default=17, help="ONNX opset (default 17)")
    p.add_argument("--no-check", action="store_true", help="skip the onnxruntime parity check")
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    import torch

    from ..errors import LabglassError
    from ..models.checkpoint import load_model
    from ..models.export import check_parity, export_onnx

    if len(args.imgsz) not in (1, 2) or any(v % 32 or v < 32 for v in args.imgsz):
        raise LabglassError("--imgsz takes H or H W, multiples of 32", record="--imgsz")
    hw = (args.imgsz[0], args.imgsz[-1])
    model, _, _ = load_model(args.weights)
    path = export_onnx(model, args.out, hw, opset=args.opset)
    print(f"exported {args.weights} -> {path} (input 1x3x{hw[0]}x{hw[1]}, dynamic batch)")
    if not args.no_check:
        g = torch.Generator().manual_seed(0)
        rep = check_parity(model, path, torch.rand(1, 3, *hw, generator=g))
        print(
            f"onnxruntime parity: max |diff| detections {rep.max_abs_detections:.2e}, "
            f"protos {rep.max_abs_protos:.2e} -> {'ok' if rep.ok else 'MISMATCH'}"
        )
        if not rep.ok:
            return 1
    return 0
