"""``forte run``: one closed-loop episode from the command line.

Example: ``forte run spring_button --k 200 --planner scripted --estimator riemannian --out runs/k200``.
Without ``--out`` the run folder is ``runs/<run name>`` (``--no-out``: no files);
``--planner cache`` without ``--plans`` replays the repository's ``experiments/plans``.
``--config FILE`` loads an EpisodeConfig JSON (a run folder's ``config.json`` replays a run);
``--set path=value`` overrides any field (e.g. ``--set mppi.num_samples=256``).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from forte_torch.exceptions import ConfigError, Interrupted

__all__ = ["HELP", "add_arguments", "run"]

HELP = "run one closed-loop episode (writes a run folder, default runs/<run name>)"


def _kv(text: str) -> tuple[str, str]:
    """``path=value`` split; the value is parsed in :func:`build_config` (JSON, else the
    text itself), where a value nested too deep is a ConfigError."""
    if "=" not in text:
        raise argparse.ArgumentTypeError(f"--set wants path=value, got {text!r}")
    key, raw = text.split("=", 1)
    return key, raw


def _planner_name(raw: str) -> str:
    """An argparse type: the planners ``forte run`` offers, or ``hf:<folder or model id>``."""
    if raw in ("scripted", "smollm2", "cache", "file") or (raw.startswith("hf:") and raw[3:]):
        return raw
    raise argparse.ArgumentTypeError(
        f"unknown planner {raw!r}; accepted: scripted, smollm2, cache, file, "
        "hf:<local folder or model id>")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("scene", nargs="?", default=None, help="scene name (default spring_button)")
    p.add_argument("--k", type=float, default=None, help="scene stiffness k [N/m]")
    p.add_argument("--planner", type=_planner_name, default=None,
                   help="scripted, smollm2, cache, file, or hf:<local folder or model id>")
    p.add_argument("--plans", default=None,
                   help="plan cache folder (planner cache/smollm2; cache default: the "
                        "repository's experiments/plans)")
    p.add_argument("--plan-file", default=None, help="plan or cache-entry JSON (planner file)")
    p.add_argument("--estimator", choices=("riemannian", "euclidean_clipped", "diagonal"),
                   default=None)
    p.add_argument("--no-validator", action="store_true", help="skip the typed validator")
    p.add_argument("--reset-on-revision", action="store_true",
                   help="re-initialise Sigma_hat to the prior on each revision (paper's code)")
    p.add_argument("--seed", type=int, default=None)
    p.add_argument("--steps", type=int, default=None, help="step budget (default 200)")
    p.add_argument("--video", action="store_true", help="write episode.mp4 into the run folder")
    p.add_argument("--out", default=None, help="run folder (default runs/<run name>)")
    p.add_argument("--no-out", action="store_true", help="write no run folder")
    p.add_argument("--config", default=None, help="EpisodeConfig JSON to start from")
    p.add_argument("--set", type=_kv, action="append", default=[], metavar="PATH=VALUE",
                   help="override a config field by dotted path (repeatable)")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")


def build_config(args: argparse.Namespace) -> Any:
    from forte_torch.runner.config import EpisodeConfig, set_path
    from forte_torch.runner.inputs import parse_json, parse_json_or_text

    data: dict[str, Any] = {}
    if args.config:
        from forte_torch._safe_io import LIMITS, read_text

        text = read_text(Path(args.config), what="config file", limit=LIMITS["config"])
        data = parse_json(text, what=f"config file {args.config!r}")
        if not isinstance(data, dict):
            raise ConfigError(f"config file {args.config!r} must hold a JSON object (an episode "
                              f"config), not a {type(data).__name__}")
        data.pop("out_dir", None)
        try:  # the file alone is a whole config (every field has a default): name it in errors
            EpisodeConfig.model_validate(data)
        except ConfigError as exc:
            raise ConfigError(f"config file {args.config!r}: {exc}") from None
    if args.scene:
        data["scene"] = args.scene
    if args.k is not None:
        data.setdefault("scene_params", {})["k"] = args.k
    if args.planner:
        data.setdefault("planner", {})["name"] = args.planner
    if args.plans:
        data.setdefault("planner", {})["cache_dir"] = args.plans
    elif data.get("planner", {}).get("name") == "cache" and not data["planner"].get("cache_dir"):
        from forte_torch._paths import shipped_plans_path

        shipped = shipped_plans_path()
        if shipped is None:
            raise ConfigError("--planner cache needs the plan cache folder: --plans DIR (the "
                              "shipped SmolLM2 plans are in the repository's experiments/plans)")
        data["planner"]["cache_dir"] = str(shipped)
    if args.plan_file:
        data.setdefault("planner", {})["plan_file"] = args.plan_file
    if args.estimator:
        data.setdefault("estimator", {})["kind"] = args.estimator
    if args.no_validator:
        data["use_validator"] = False
    if args.reset_on_revision:
        data["keep_matrix"] = False
    if args.seed is not None:
        data["seed"] = args.seed
    if args.steps is not None:
        data["steps"] = args.steps
    if args.video:
        data["video"] = True
    if args.out and args.no_out:
        raise ConfigError("--out and --no-out contradict each other; give one")
    if args.out:
        data["out_dir"] = args.out
    for key, raw in args.set:
        set_path(data, key, parse_json_or_text(raw, what=f"--set {key}"), what="--set")
    cfg = EpisodeConfig.model_validate(data)
    if cfg.out_dir is None and not args.no_out:
        from forte_torch._safe_io import check_path_component

        name = check_path_component(cfg.run_name, "run name")  # the folder stays under runs/
        cfg = cfg.model_copy(update={"out_dir": str(Path("runs") / name)})
    return cfg


def run(args: argparse.Namespace) -> int:
    cfg = build_config(args)
    if cfg.video and cfg.out_dir is None:
        raise ConfigError("--video needs a run folder (the MP4 goes there): drop --no-out")
    from forte_torch.runner.loop import run_episode
    from forte_torch.runner.report import run_table

    try:
        summary = run_episode(cfg)
    except KeyboardInterrupt:
        where = (f"its step log so far is in {cfg.out_dir}; the same command starts it over"
                 if cfg.out_dir is not None else "nothing was written (--no-out)")
        raise Interrupted(f"run {cfg.run_name} stopped before it finished; {where}") from None
    if args.json:
        print(json.dumps(summary.to_dict(), indent=1))
    else:
        print(run_table([summary]))
        print(f"wall {summary.timing.get('wall_s', 0):.2f} s"
              + (f"; run folder {summary.run_dir}" if summary.run_dir else ""))
        if summary.error:
            print(f"error: {summary.error}")
    return 0 if summary.status in ("success", "budget") else 1
