"""The ``tprl robustness`` command (:mod:`tprl.robustness`)."""

from __future__ import annotations

from .options import add_study_options, progress_bars, read_toml, study_options

__all__ = ["add_commands", "robustness_config"]


def add_commands(subparsers) -> None:
    """Register ``tprl robustness`` on an argparse sub-parsers object."""
    p = subparsers.add_parser(
        "robustness",
        help="how far the 3PRL points move when the landmarks, the surface or the resolution change",
        description="Move the reference points by random surface displacements, add vertex noise, remesh to "
                    "other resolutions; measure how far the 3PRL points move (three-polar vs unipolar) and "
                    "what it does to retrieval. Options given here override those of --config (its "
                    "[robustness] and [study] tables), which override the defaults.",
    )
    add_study_options(p)
    p.add_argument("--sigmas", help="landmark displacement sigmas in mm, comma-separated (default 0,1,2,3,5)")
    p.add_argument("--noise-sigmas", help="vertex noise sigmas in mm, comma-separated (default 0,0.2,0.5,1)")
    p.add_argument("--resolutions", help="target vertex counts, comma-separated (default 4000,8000,12000)")
    p.add_argument("--trials", type=int, help="random draws per scan and setting (default 3)")
    p.add_argument("--perturbation-seed", type=int, help="seed of the perturbations (default 0)")
    p.add_argument("--no-retrieval", dest="retrieval", action="store_false", default=None,
                   help="only the point displacements")
    p.add_argument("--quick", action="store_true",
                   help="a small run: 2 subjects, 3 expressions, 3000 vertices, K=8, M=12, 1 trial")
    p.set_defaults(run=_run_robustness)


def robustness_config(args):
    """The :class:`~tprl.robustness.RobustnessConfig` of the parsed arguments (flags over --config over defaults)."""
    from ..robustness import QUICK_OPTIONS, QUICK_STUDY, RobustnessConfig

    options = read_toml(args.config, "robustness")
    tables = [read_toml(args.config, "study"), options.pop("study", {})]
    if args.quick:
        tables.append(QUICK_STUDY)
        options.update(QUICK_OPTIONS)
    options["study"] = study_options(args, *tables)
    for name in ("sigmas", "noise_sigmas", "resolutions", "trials", "retrieval"):
        if getattr(args, name) is not None:
            options[name] = getattr(args, name)
    if args.perturbation_seed is not None:
        options["seed"] = args.perturbation_seed
    return RobustnessConfig.from_dict(options)


def _run_robustness(args):
    from ..robustness import run_robustness, write_robustness

    config = robustness_config(args)
    result = run_robustness(config, progress=progress_bars)
    written = write_robustness(result, args.out)
    print(f"robustness of {len(result.scans)} scans ({config.study.source}), {config.trials} trial(s), "
          f"{result.seconds['total']:.1f} s; wrote {len(written)} files to {args.out}")
    print(result.table())
    if result.failures:
        print(f"{len(result.failures)} perturbed face(s) could not be described: see robustness.md")
    if result.skipped:
        print(f"skipped {len(result.skipped)}: see robustness.md")
    return 0
