"""The command line starts at once: parsing the arguments and ``--help`` import no heavy library.

Each check runs in a fresh interpreter (a subprocess), since this one has long imported everything.
The defaults some help texts write out are checked against the library's own.
"""

from __future__ import annotations

import argparse
import inspect
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from tprl.cli import build_parser

#: What ``import tprl.cli``, ``--help`` and ``--version`` must not load: the heavy libraries (each takes from
#: 0.1 s to a second to import), and numpy, scipy and libigl, which the library needs and the parsing does not.
HEAVY = ("open3d", "matplotlib", "numba", "pymeshlab", "dask", "numpy", "scipy", "igl")

ROOT = Path(__file__).resolve().parents[1]

#: Runs the CLI on sys.argv[1:] (or only imports it and builds the parser, with no argument), then prints
#: the heavy modules it loaded as JSON, whatever the exit status.
CHILD = """
import json, sys
HEAVY = {heavy!r}
argv = sys.argv[1:]
try:
    import tprl.cli
    if argv:
        tprl.cli.main(argv)
    else:
        tprl.cli.build_parser()
except SystemExit:
    pass
finally:
    print(json.dumps(sorted(m for m in sys.modules if m.split(".")[0] in HEAVY)), file=sys.__stderr__)
"""


def _heavy_modules_loaded(*argv) -> list:
    done = subprocess.run([sys.executable, "-c", CHILD.format(heavy=HEAVY), *argv], capture_output=True,
                          text=True, cwd=ROOT, timeout=60, env=_child_env())
    assert done.returncode == 0, done.stderr
    return json.loads(done.stderr.strip().splitlines()[-1])


def _child_env() -> dict:
    """This checkout's tprl first, whatever is installed."""
    paths = [str(ROOT), *filter(None, os.environ.get("PYTHONPATH", "").split(os.pathsep))]
    return {**os.environ, "PYTHONPATH": os.pathsep.join(paths)}


def _commands(parser, prefix=()):
    """Every command and sub-command of the parser, as argument lists (``["cache", "verify"]``)."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield [*prefix, name]
                yield from _commands(sub, (*prefix, name))


COMMANDS = list(_commands(build_parser()))


def test_the_commands_are_found():
    assert ["describe"] in COMMANDS and ["cache", "verify"] in COMMANDS and len(COMMANDS) >= 15


def test_importing_the_cli_loads_no_heavy_library():
    assert _heavy_modules_loaded() == []


@pytest.mark.parametrize("argv", [["--version"], ["--help"]])
def test_version_and_help_load_no_heavy_library(argv):
    assert _heavy_modules_loaded(*argv) == []


@pytest.mark.parametrize("command", COMMANDS, ids=" ".join)
def test_every_help_loads_no_heavy_library(command):
    assert _heavy_modules_loaded(*command, "--help") == []


# ------------------------------------------------------------------ defaults written in help texts


def _subparser(*command):
    parser = build_parser()
    for name in command:
        action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
        parser = action.choices[name]
    return parser


def _help(command, flag) -> str:
    return next(a.help for a in _subparser(*command)._actions if flag in a.option_strings)


def _written_default(command, flag) -> str:
    match = re.search(r"\(default ([^;)]+)", _help(command, flag))
    assert match, (command, flag)
    return match.group(1)


def _numbers(values) -> str:
    return ",".join(f"{v:g}" for v in values)


def test_the_written_defaults_are_the_library_defaults():
    from tprl.ablation import AblationConfig
    from tprl.landmarks import DetectConfig
    from tprl.robustness import RobustnessConfig
    from tprl.study import fit_population_weights

    robustness = RobustnessConfig()
    assert _written_default(["robustness"], "--sigmas") == _numbers(robustness.sigmas)
    assert _written_default(["robustness"], "--noise-sigmas") == _numbers(robustness.noise_sigmas)
    assert _written_default(["robustness"], "--resolutions") == _numbers(robustness.resolutions)
    assert _written_default(["robustness"], "--trials") == str(robustness.trials)
    assert _written_default(["robustness"], "--perturbation-seed") == str(robustness.seed)
    ablation = AblationConfig()
    assert _written_default(["ablate"], "--levels-grid") == _numbers(ablation.levels_grid)
    assert _written_default(["ablate"], "--lines-grid") == _numbers(ablation.lines_grid)
    assert _written_default(["ablate"], "--geodesics") == ",".join(ablation.geodesics)
    assert _written_default(["ablate"], "--metric") == ablation.metric
    assert f"from {','.join(ablation.reference_sets)} (default all)" in _help(["ablate"], "--reference-sets")
    assert float(_written_default(["landmarks"], "--min-confidence")) == DetectConfig().min_confidence
    impostors = inspect.signature(fit_population_weights).parameters["impostors"].default
    assert _written_default(["fit-weights"], "--impostors") == str(impostors)
    assert _subparser("fit-weights").get_default("impostors") == impostors


def test_the_quick_robustness_run_is_described_as_it_is():
    from tprl.robustness import QUICK_OPTIONS, QUICK_STUDY

    s = QUICK_STUDY
    described = (f"{s['subjects']} subjects, {len(s['expressions'])} expressions, {s['target_vertices']} vertices, "
                 f"K={s['levels']}, M={s['lines']}, {QUICK_OPTIONS['trials']} trial")
    assert described in _help(["robustness"], "--quick")


def test_the_metric_names_are_the_metrics():
    from tprl.config.distances import DESCRIPTOR_METRICS
    from tprl.distances import METRICS

    assert tuple(METRICS) == DESCRIPTOR_METRICS
    assert _subparser("compare")._option_string_actions["--metric"].choices == DESCRIPTOR_METRICS


def test_the_help_names_every_mesh_format():
    from tprl.io import MESH_EXTENSIONS, RANGE_IMAGE_EXTENSIONS

    for command in (["describe"], ["preprocess"], ["landmarks"], ["geodesics-check"]):
        text = next(a.help for a in _subparser(*command)._actions if a.dest == "mesh")
        missing = [e for e in (*MESH_EXTENSIONS, *RANGE_IMAGE_EXTENSIONS)
                   if e != ".vrml" and not re.search(rf"{re.escape(e)}(?![\w.])", text)]  # .vrml: .wrl's other spelling
        assert missing == [], (command, text)
