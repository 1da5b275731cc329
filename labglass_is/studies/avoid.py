"""A simulated Table IV: online collision avoidance around triangulated glassware.

Each trial puts 1 (Easy), 2 (Medium) or 3 (Hard) vessels on the table
(``labglass_is.synth.make_scene``). A tool, a sphere of ``tool_radius``, must move from a start
on one side of the objects to a goal on the other along a line through them. The simulation is
time-stepped at the camera's frame rate and runs the two halves of the paper's Algorithm 1 in
lock-step:

* perception: each frame the camera (following a view plan, independent of the tool) sees the
  exact visible masks (optionally jittered / dropped), the tracker
  (:class:`~labglass_is.geometry.tracking.Tracker`) associates them and re-triangulates, and
  every track with an estimate becomes a safety box (category size + covariance margin);
* planning: when the obstacle map changes and the remaining path now hits a box (inflated by the
  tool radius), the planner (own RRT-Connect with shortcut smoothing) replans from the tool's
  current position; meanwhile the tool advances along its current path at ``tool_speed``.

A trial succeeds when the tool reaches the goal and its executed path never comes within
``tool_radius`` of a true mesh (exact point-triangle distances, path sampled every 2 mm).
Reported: success rate per level, plan and replan times, time to the first valid centroid,
per-frame perception latency.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..atomic import write_json, write_text
from ..errors import LabglassError
from ..geometry.camera import D435I_640x480, Intrinsics
from ..geometry.centroids import mask_box_centre, mask_centroid
from ..geometry.safety import AUTHORS_BOX_SIZE, SafetyBox, safety_box
from ..geometry.tracking import Tracker, TrackerConfig
from ..predictions import InstancePredictions
from ..progress import Progress
from ..synth.render import render_masks
from ..synth.scene import make_scene
from ..synth.trajectory import arc_trajectory
from ..taxonomy import default_taxonomy
from .table3 import VESSELS, centroid_to_box_offset

LEVELS = {"Easy": 1, "Medium": 2, "Hard": 3}


# --------------------------------------------------------------------------------------------
# Collision geometry
# --------------------------------------------------------------------------------------------


def segments_hit_boxes(a: np.ndarray, b: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Slab test: does segment a->b (…, 3) intersect any box [lo, hi] (M, 3)? Returns (…,)."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    if len(lo) == 0:
        return np.zeros(a.shape[:-1], dtype=bool)
    d = (b - a)[..., None, :]
    o = a[..., None, :]
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / d
        t1 = (lo - o) * inv
        t2 = (hi - o) * inv
    tmin = np.where(np.isnan(t1), -np.inf, np.minimum(t1, t2))
    tmax = np.where(np.isnan(t2), np.inf, np.maximum(t1, t2))
    # parallel to a slab: inside it or never
    par = d == 0
    inside = (o >= lo) & (o <= hi)
    tmin = np.where(par, np.where(inside, -np.inf, np.inf), tmin)
    tmax = np.where(par, np.where(inside, np.inf, -np.inf), tmax)
    enter = np.maximum(tmin.max(axis=-1), 0.0)
    leave = np.minimum(tmax.min(axis=-1), 1.0)
    return (enter <= leave).any(axis=-1)


def points_in_boxes(p: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    if len(lo) == 0:
        return np.zeros(np.asarray(p).shape[:-1], dtype=bool)
    p = np.asarray(p)[..., None, :]
    return ((p >= lo) & (p <= hi)).all(axis=-1).any(axis=-1)


def point_triangle_distance(p: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """Distance from points (N, 3) to triangles (F, 3, 3): (N, F), exact (Ericson, RTCD 5.1.5,
    with the barycentric regions written as masks)."""
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    ab, ac = b - a, c - a
    ap = p[:, None, :] - a[None]
    d1 = np.einsum("fk,nfk->nf", ab, ap)
    d2 = np.einsum("fk,nfk->nf", ac, ap)
    bp = p[:, None, :] - b[None]
    d3 = np.einsum("fk,nfk->nf", ab, bp)
    d4 = np.einsum("fk,nfk->nf", ac, bp)
    cp = p[:, None, :] - c[None]
    d5 = np.einsum("fk,nfk->nf", ab, cp)
    d6 = np.einsum("fk,nfk->nf", ac, cp)
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2
    with np.errstate(divide="ignore", invalid="ignore"):
        denom = 1.0 / (va + vb + vc)
        v_in = vb * denom
        w_in = vc * denom
        t_ab = d1 / (d1 - d3)
        t_ac = d2 / (d2 - d6)
        t_bc = (d4 - d3) / ((d4 - d3) + (d5 - d6))
    # closest point = a + v*ab + w*ac, region by region (later assignments win)
    v = v_in.copy()
    w = w_in.copy()
    r_bc = (va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0)
    v = np.where(r_bc, 1 - t_bc, v)
    w = np.where(r_bc, t_bc, w)
    r_ac = (vb <= 0) & (d2 >= 0) & (d6 <= 0)
    v = np.where(r_ac, 0.0, v)
    w = np.where(r_ac, t_ac, w)
    r_ab = (vc <= 0) & (d1 >= 0) & (d3 <= 0)
    v = np.where(r_ab, t_ab, v)
    w = np.where(r_ab, 0.0, w)
    r_c = (d6 >= 0) & (d5 <= d6)
    v = np.where(r_c, 0.0, v)
    w = np.where(r_c, 1.0, w)
    r_b = (d3 >= 0) & (d4 <= d3)
    v = np.where(r_b, 1.0, v)
    w = np.where(r_b, 0.0, w)
    r_a = (d1 <= 0) & (d2 <= 0)
    v = np.where(r_a, 0.0, v)
    w = np.where(r_a, 0.0, w)
    v = np.nan_to_num(v)
    w = np.nan_to_num(w)
    q = a[None] + v[..., None] * ab[None] + w[..., None] * ac[None]
    return np.linalg.norm(p[:, None, :] - q, axis=-1)


def path_clearance(
    path: np.ndarray, meshes: list[tuple[np.ndarray, np.ndarray]], step: float = 0.002
) -> float:
    """Smallest distance between the polyline ``path`` (sampled every ``step``) and any mesh."""
    path = np.asarray(path, dtype=np.float64)
    if len(path) < 2:
        samples = path
    else:
        segs = []
        for p, q in zip(path[:-1], path[1:]):
            n = max(int(np.ceil(np.linalg.norm(q - p) / step)), 1)
            segs.append(p + (q - p) * (np.arange(n)[:, None] / n))
        segs.append(path[-1:])
        samples = np.vstack(segs)
    best = np.inf
    for v, f in meshes:
        lo, hi = v.min(axis=0), v.max(axis=0)
        # only samples near this mesh's box need exact distances
        gap = np.linalg.norm(np.maximum(lo - samples, 0) + np.maximum(samples - hi, 0), axis=1)
        best = min(best, float(gap.min()))
        near = samples[gap < 0.05]
        tri = v[f]
        for s in range(0, len(near), 256):
            best = min(best, float(point_triangle_distance(near[s : s + 256], tri).min()))
    return best


# --------------------------------------------------------------------------------------------
# RRT-Connect
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class PlannerConfig:
    step: float = 0.02
    max_iterations: int = 4000
    goal_bias: float = 0.1
    shortcut_iterations: int = 80
    bounds_lo: tuple[float, float, float] = (0.15, -0.45, 0.0)
    bounds_hi: tuple[float, float, float] = (0.95, 0.45, 0.45)


class RRTConnect:
    """Bidirectional RRT (Kuffner & LaValle 2000) in the tool's 3D position space against
    axis-aligned boxes already inflated by the tool radius."""

    def __init__(
        self, lo: np.ndarray, hi: np.ndarray, cfg: PlannerConfig, rng: np.random.Generator
    ):
        self.lo, self.hi, self.cfg, self.rng = lo, hi, cfg, rng
        self.blo = np.asarray(cfg.bounds_lo)
        self.bhi = np.asarray(cfg.bounds_hi)

    def free(self, p: np.ndarray) -> bool:
        return bool(np.all(p >= self.blo) and np.all(p <= self.bhi)) and not bool(
            points_in_boxes(p, self.lo, self.hi)
        )

    def edge_free(self, a: np.ndarray, b: np.ndarray) -> bool:
        return not bool(segments_hit_boxes(a, b, self.lo, self.hi))

    def _extend(self, nodes: list, parents: list, target: np.ndarray) -> tuple[str, int]:
        arr = np.asarray(nodes)
        i = int(np.argmin(np.einsum("nk,nk->n", arr - target, arr - target)))
        near = arr[i]
        d = target - near
        dist = float(np.linalg.norm(d))
        new = target if dist <= self.cfg.step else near + d / dist * self.cfg.step
        if not self.free(new) or not self.edge_free(near, new):
            return "trapped", -1
        nodes.append(new)
        parents.append(i)
        return ("reached" if dist <= self.cfg.step else "advanced"), len(nodes) - 1

    def _connect(self, nodes: list, parents: list, target: np.ndarray) -> tuple[str, int]:
        while True:
            status, idx = self._extend(nodes, parents, target)
            if status != "advanced":
                return status, idx

    @staticmethod
    def _branch(nodes: list, parents: list, i: int) -> list[np.ndarray]:
        out = []
        while i != -1:
            out.append(nodes[i])
            i = parents[i]
        return out

    def plan(self, start: np.ndarray, goal: np.ndarray) -> list[np.ndarray] | None:
        if self.edge_free(start, goal):
            return [start, goal]
        ta, pa = [start], [-1]
        tb, pb = [goal], [-1]
        a_is_start = True
        for _ in range(self.cfg.max_iterations):
            if self.rng.random() < self.cfg.goal_bias:
                sample = tb[0]
            else:
                sample = self.rng.uniform(self.blo, self.bhi)
            status, ia = self._extend(ta, pa, sample)
            if status != "trapped":
                status_b, ib = self._connect(tb, pb, ta[ia])
                if status_b == "reached":
                    path_a = self._branch(ta, pa, ia)[::-1]
                    path_b = self._branch(tb, pb, ib)[1:]
                    path = path_a + path_b
                    if not a_is_start:
                        path = path[::-1]
                    return self._shortcut(path)
            ta, pa, tb, pb = tb, pb, ta, pa
            a_is_start = not a_is_start
        return None

    def _shortcut(self, path: list[np.ndarray]) -> list[np.ndarray]:
        path = list(path)
        for _ in range(self.cfg.shortcut_iterations):
            if len(path) < 3:
                break
            i, j = sorted(self.rng.choice(len(path), 2, replace=False))
            if j - i < 2:
                continue
            if self.edge_free(path[i], path[j]):
                path = path[: i + 1] + path[j:]
        return path


# --------------------------------------------------------------------------------------------
# The online simulation
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class AvoidConfig:
    trials_per_level: int = 10
    levels: tuple[str, ...] = ("Easy", "Medium", "Hard")
    seed: int = 0
    tool_radius: float = 0.03
    tool_speed: float = 0.1  # m/s
    tool_height: float = 0.06  # m above the table: through the vessels
    fps: float = 10.0
    views: int = 25
    arc_span_deg: float = 60.0
    camera_distance: float = 0.6
    centroid: str = "mask"
    noise_px: float = 0.5
    drop_rate: float = 0.0
    box: str = "category"  # category | authors
    k_sigma: float = 3.0
    box_sigma_px: float = 2.0
    extra_margin: float = 0.0
    max_time_s: float = 30.0
    intrinsics: Intrinsics = D435I_640x480
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    out_dir: Path | None = None
    plots: bool = True

    def __post_init__(self) -> None:
        bad = [lv for lv in self.levels if lv not in LEVELS]
        if bad:
            raise LabglassError(f"unknown level(s) {bad}; expected {list(LEVELS)}")
        if self.box not in ("category", "authors"):
            raise LabglassError("box must be 'category' or 'authors'")
        if self.views < 0:
            raise LabglassError("views must be >= 0 (0 = no perception, a blind baseline)")
        if self.tool_radius <= 0 or self.tool_speed <= 0 or self.fps <= 0:
            raise LabglassError("tool_radius, tool_speed and fps must be positive")


@dataclass
class TrialResult:
    level: str
    seed: int
    categories: list[str]
    success: bool
    reason: str
    reached_goal: bool
    clearance_m: float
    plan_time_s: float
    replan_times_s: list[float]
    first_centroid_s: float | None
    frame_latency_ms: list[float]
    sim_time_s: float
    path_length_m: float
    start: list[float]
    goal: list[float]
    executed_path: list[list[float]]
    boxes: list[dict]
    true_aabbs: list[list[list[float]]]


def _boxes_from_tracker(
    tracker: Tracker, cfg: AvoidConfig, offsets: dict[int, np.ndarray]
) -> list[SafetyBox]:
    tax = default_taxonomy()
    out = []
    for t in tracker.estimates():
        cat = t.category_id
        out.append(
            safety_box(
                t.point,
                cat,
                object_id=f"track_{t.id}_{tax.by_id(cat).name}",
                covariance=t.estimate.covariance,
                k_sigma=cfg.k_sigma,
                taxonomy=tax,
                fixed_size=AUTHORS_BOX_SIZE if cfg.box == "authors" else None,
                centre_offset=offsets.get(cat) if cfg.box == "category" else None,
            )
        )
    return out


def _inflated(
    boxes: list[SafetyBox], r: float, table_z: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    if not boxes:
        return np.zeros((0, 3)), np.zeros((0, 3))
    lo = np.array([b.lower for b in boxes]) - r
    hi = np.array([b.upper for b in boxes]) + r
    return lo, hi


def _replan(
    pos: np.ndarray,
    goal: np.ndarray,
    executed: list[np.ndarray],
    lo: np.ndarray,
    hi: np.ndarray,
    pcfg: PlannerConfig,
    rng: np.random.Generator,
) -> list[np.ndarray]:
    """Waypoints from ``pos`` to ``goal`` avoiding the inflated boxes; [] if none is found.

    When a new (or grown) box has swallowed the tool's own position, planning from there would
    have to ignore that box, i.e. drive through the object; instead the tool retreats along its
    executed path to the latest point outside every box and plans onward from there.
    """
    start = pos
    retreat: list[np.ndarray] = []
    if len(lo) and points_in_boxes(pos, lo, hi):
        for k in range(len(executed) - 1, -1, -1):
            if not points_in_boxes(executed[k], lo, hi):
                start = executed[k]
                retreat = [np.asarray(p).copy() for p in executed[k:][::-1]]
                break
        else:
            return []  # boxed in since the start: hold and wait for a better map
    new = RRTConnect(lo, hi, pcfg, rng).plan(np.asarray(start).copy(), goal)
    if new is None:
        return []
    return retreat + [np.asarray(p) for p in new[1:]]


def run_trial(level: str, seed: int, cfg: AvoidConfig) -> TrialResult:
    """One online trial (see the module docstring)."""
    rng = np.random.default_rng([cfg.seed, seed, LEVELS[level]])
    n = LEVELS[level]
    names = [VESSELS[i] for i in rng.choice(len(VESSELS), n, replace=False)]
    sc = make_scene(int(seed * 10 + n), n, names)
    offsets = {o.category_id: centroid_to_box_offset(o.mesh) for o in sc.objects}
    meshes = [(o.vertices, o.faces) for o in sc.objects]
    lo_all = np.min([o.aabb_min for o in sc.objects], axis=0)
    hi_all = np.max([o.aabb_max for o in sc.objects], axis=0)
    # the straight line from start to goal runs through the middle of the objects
    yc = float(np.mean([o.centroid[1] for o in sc.objects]))
    z = cfg.tool_height
    start = np.array([lo_all[0] - 0.12 - cfg.tool_radius, yc, z])
    goal = np.array([hi_all[0] + 0.12 + cfg.tool_radius, yc, z])
    target = np.mean([o.centroid for o in sc.objects], axis=0)
    half = cfg.arc_span_deg / 2
    poses = (
        []
        if cfg.views == 0
        else arc_trajectory(
            target,
            n=cfg.views,
            distance=cfg.camera_distance,
            azimuth_start_deg=180 - half,
            azimuth_end_deg=180 + half,
        )
    )
    tracker = Tracker(
        cfg.intrinsics,
        TrackerConfig(
            centroid=cfg.centroid if cfg.centroid in ("mask", "box") else "mask",
            centroid_sigma_px=cfg.box_sigma_px,
        ),
    )
    planner_rng = np.random.default_rng([cfg.seed, seed, 7])
    dt = 1.0 / cfg.fps
    pos = start.copy()
    executed = [pos.copy()]
    path: list[np.ndarray] = [start, goal]  # nothing is known yet: straight to the goal
    plan_time = 0.0
    replans: list[float] = []
    latencies: list[float] = []
    first_centroid = None
    boxes: list[SafetyBox] = []
    n_frames_total = int(cfg.max_time_s * cfg.fps)
    reached = False
    reason = ""
    first_plan_done = False
    for k in range(n_frames_total):
        t_now = k * dt
        # --- perception: one frame ---
        if k < len(poses):
            T = poses[k]
            masks = render_masks(sc, cfg.intrinsics, T)
            t0 = time.perf_counter()
            keep = [
                j
                for j, m in enumerate(masks)
                if m.sum() >= 50 and not (cfg.drop_rate and rng.random() < cfg.drop_rate)
            ]
            if keep:
                pred = InstancePredictions.from_masks(
                    np.stack([masks[j] for j in keep]),
                    np.full(len(keep), 0.9),
                    np.array([sc.objects[j].category_id for j in keep]),
                )
                pts = None
                if cfg.noise_px > 0:
                    f = mask_centroid if cfg.centroid == "mask" else mask_box_centre
                    pts = np.stack([f(masks[j]) for j in keep]) + rng.normal(
                        0, cfg.noise_px, (len(keep), 2)
                    )
                tracker.update(pred, T, points=pts)
            else:
                tracker.update(
                    InstancePredictions.empty(cfg.intrinsics.height, cfg.intrinsics.width), T
                )
            new_boxes = _boxes_from_tracker(tracker, cfg, offsets)
            latencies.append((time.perf_counter() - t0) * 1000)
            if new_boxes and first_centroid is None:
                first_centroid = t_now
            map_changed = bool(new_boxes) and (
                len(new_boxes) != len(boxes)
                or any(a.centre != b.centre or a.size != b.size for a, b in zip(new_boxes, boxes))
            )
            boxes = new_boxes
        else:
            map_changed = False
        # --- planning: replan when the remaining path hits the (new) map ---
        lo, hi = _inflated(boxes, cfg.tool_radius + cfg.extra_margin)
        if map_changed:
            remaining = [pos, *path]
            hits = any(
                segments_hit_boxes(a, b, lo, hi) for a, b in zip(remaining[:-1], remaining[1:])
            )
            if hits:
                t0 = time.perf_counter()
                path = _replan(pos, goal, executed, lo, hi, cfg.planner, planner_rng)
                took = time.perf_counter() - t0
                if not first_plan_done:
                    plan_time = took
                    first_plan_done = True
                else:
                    replans.append(took)
        if not path:
            # no plan: hold position and retry (the map may change with the next frame)
            path = _replan(pos, goal, executed, lo, hi, cfg.planner, planner_rng)
            if not path:
                executed.append(pos.copy())
                continue
        # --- execution: advance along the path for one frame ---
        budget = cfg.tool_speed * dt
        while budget > 0 and path:
            d = path[0] - pos
            dist = float(np.linalg.norm(d))
            if dist <= budget:
                pos = path.pop(0).copy()
                budget -= dist
            else:
                pos = pos + d / dist * budget
                budget = 0.0
            executed.append(pos.copy())
        if not path and np.linalg.norm(pos - goal) < 1e-9:
            reached = True
            break
    ex = np.asarray(executed)
    clearance = path_clearance(ex, meshes)
    touched = clearance < cfg.tool_radius
    success = reached and not touched
    if touched:
        reason = f"touched a true mesh (clearance {clearance * 1000:.1f} mm < radius)"
    elif not reached:
        reason = "did not reach the goal in time"
    return TrialResult(
        level=level,
        seed=seed,
        categories=names,
        success=bool(success),
        reason=reason or "ok",
        reached_goal=reached,
        clearance_m=float(clearance),
        plan_time_s=plan_time,
        replan_times_s=replans,
        first_centroid_s=first_centroid,
        frame_latency_ms=latencies,
        sim_time_s=(k + 1) * dt,
        path_length_m=float(np.sum(np.linalg.norm(np.diff(ex, axis=0), axis=1))),
        start=start.tolist(),
        goal=goal.tolist(),
        executed_path=ex[:: max(len(ex) // 400, 1)].tolist(),
        boxes=[b.to_dict() for b in boxes],
        true_aabbs=[[o.aabb_min.tolist(), o.aabb_max.tolist()] for o in sc.objects],
    )


@dataclass
class AvoidReport:
    config: dict
    trials: list[TrialResult]
    summary: dict

    def to_dict(self) -> dict:
        return {
            "config": self.config,
            "summary": self.summary,
            "trials": [asdict(t) for t in self.trials],
        }

    def to_markdown(self) -> str:
        s = self.summary
        lines = [
            "### Table IV (simulated): online avoidance with triangulated safety boxes",
            "",
            f"tool sphere r = {self.config['tool_radius'] * 100:g} cm at "
            f"{self.config['tool_speed']:g} m/s, camera {self.config['views']} views over "
            f"{self.config['arc_span_deg']:g}° at {self.config['fps']:g} fps, "
            f"{self.config['centroid']} centroid + {self.config['noise_px']:g} px, "
            f"{self.config['box']} boxes",
            "",
            "| Level | Vessels | Trials | Success | Rate | first plan (ms) | replans/trial "
            "| replan (ms, median) | first centroid (s) | perception (ms/frame) |",
            "|---|---|---|---|---|---|---|---|---|---|",
        ]
        for lv, r in s["per_level"].items():
            lines.append(
                f"| {lv} | {LEVELS[lv]} | {r['trials']} | {r['successes']} | "
                f"{r['success_rate'] * 100:.1f} % | {_fmt(r['plan_ms_median'])} | "
                f"{r['replans_mean']:.1f} | {_fmt(r['replan_ms_median'])} | "
                f"{_fmt(r['first_centroid_s_median'], 2)} | {_fmt(r['latency_ms_median'])} |"
            )
        lines += [
            f"| All | | {s['trials']} | {s['successes']} | {s['success_rate'] * 100:.1f} % "
            "| | | | | |",
            "",
            "Paper (real UR5e): 93.3 % success. Failures: "
            + (
                "; ".join(
                    f"{t.level} seed {t.seed}: {t.reason}" for t in self.trials if not t.success
                )
                or "none"
            ),
        ]
        return "\n".join(lines) + "\n"


def _fmt(x: float, nd: int = 1) -> str:
    return "–" if x is None or not np.isfinite(x) else f"{x:.{nd}f}"


def _med(xs: list[float]) -> float:
    return float(np.median(xs)) if xs else float("nan")


def summarise(trials: list[TrialResult], levels: tuple[str, ...]) -> dict:
    per = {}
    for lv in levels:
        ts = [t for t in trials if t.level == lv]
        per[lv] = {
            "trials": len(ts),
            "successes": sum(t.success for t in ts),
            "success_rate": float(np.mean([t.success for t in ts])) if ts else float("nan"),
            "plan_ms_median": _med([t.plan_time_s * 1000 for t in ts]),
            "replans_mean": float(np.mean([len(t.replan_times_s) for t in ts])) if ts else 0.0,
            "replan_ms_median": _med([x * 1000 for t in ts for x in t.replan_times_s]),
            "first_centroid_s_median": _med(
                [t.first_centroid_s for t in ts if t.first_centroid_s is not None]
            ),
            "latency_ms_median": _med([x for t in ts for x in t.frame_latency_ms]),
        }
    return {
        "trials": len(trials),
        "successes": sum(t.success for t in trials),
        "success_rate": float(np.mean([t.success for t in trials])) if trials else float("nan"),
        "per_level": per,
    }


def run_avoid(config: AvoidConfig | None = None, progress: bool = False) -> AvoidReport:
    """Run every trial; write ``table4.md``, ``table4.json`` and plots into ``out_dir``."""
    cfg = config or AvoidConfig()
    trials = []
    jobs = [(lv, s) for lv in cfg.levels for s in range(cfg.trials_per_level)]
    bar = Progress(len(jobs), "avoid trials", unit="trial", enabled=progress)
    for lv, s in bar.wrap(jobs):
        trials.append(run_trial(lv, s, cfg))
    summary = summarise(trials, cfg.levels)
    cdict = {k: v for k, v in asdict(cfg).items() if k not in ("intrinsics", "out_dir")}
    report = AvoidReport(config=cdict, trials=trials, summary=summary)
    if cfg.out_dir is not None:
        out = Path(cfg.out_dir)
        doc = report.to_dict()
        write_json(out / "table4.json", _json_safe(doc))
        write_text(out / "table4.md", report.to_markdown())
        if cfg.plots:
            from .plots import avoid_plots

            avoid_plots(summary, doc["trials"], out)
    return report


def _json_safe(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {k: _json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_json_safe(v) for v in obj]
    if isinstance(obj, float) and not np.isfinite(obj):
        return None
    if isinstance(obj, np.generic):
        return _json_safe(obj.item())
    return obj
