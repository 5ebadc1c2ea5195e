"""The argument parser of every command (``minisim --help``)."""

from __future__ import annotations

import argparse
from pathlib import Path

from minisim.cli.common import (
    MAX_REPRODUCE_SEEDS,
    MAX_SEARCH_SEEDS,
    MAX_VALUE_SEEDS,
    add_executor,
    add_set,
    count_arg,
    duration_arg,
    seed_arg,
)
from minisim.studies.reproduction.readings import DEFAULT_READINGS, READINGS


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="minisim", description="Simulate the social robot Mini living in a home."
    )
    from minisim import __version__

    parser.add_argument("--version", action="version", version=f"minisim {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="run one scenario file")
    run.add_argument("scenario", type=Path, help="scenario file (TOML, see scenarios/README.md)")
    run.add_argument("--seed", type=seed_arg, default=0, help="non-negative integer (default 0)")
    run.add_argument(
        "--duration", type=duration_arg, help='simulated time, e.g. "1d", "12h" (default: scenario)'
    )
    run.add_argument(
        "--mode", choices=("shared", "twins"), help="comparison protocol, D-13 (default: scenario)"
    )
    run.add_argument(
        "--out",
        type=Path,
        help="trace path (default traces/<scenario>-seed<N>.mcap); the summary goes to "
        "PATH.summary.json",
    )
    run.add_argument(
        "--no-trace",
        action="store_true",
        help="do not write the MCAP trace (the summary goes to traces/<scenario>-seed<N>"
        ".summary.json, or PATH without .mcap + .summary.json)",
    )
    add_set(run)
    run.add_argument(
        "--oracle",
        type=Path,
        metavar="ORACLE.json",
        help="the oracle of this scenario (minisim oracle), to report each learner's regret; "
        "default: oracles/<scenario>/oracle-wellbeing.json if it was found for this world",
    )
    run.add_argument(
        "--force",
        action="store_true",
        help="replace existing files at the output paths even if minisim did not write them",
    )
    run.add_argument(
        "--plot",
        action="store_true",
        help="also draw the whole run as a PNG beside the summary (as minisim plot does)",
    )
    run.add_argument("--quiet", action="store_true", help="no progress bar and no tables")
    plot = sub.add_parser(
        "plot",
        help="draw a run as one PNG: wellbeing, behaviours, temperature, failures, policy",
        description="Draw a run of minisim run from its summary JSON or its MCAP trace: "
        "wellbeing over the whole run (one panel per robot in twins mode), the share of each "
        "hour in each behaviour, the temperature, failures per hour and the greedy policies "
        "beside the paper's Fig. 7.",
    )
    plot.add_argument(
        "source",
        type=Path,
        help="a run's summary (.summary.json) or trace (.mcap), or a study's folder (its "
        "figures are drawn again into FOLDER/figures/)",
    )
    plot.add_argument(
        "--out",
        type=Path,
        metavar="PNG",
        help="where to write (default: beside the source, X.mcap or X.mcap.summary.json -> "
        "X.mcap.png, X.summary.json -> X.png)",
    )
    plot.add_argument(
        "--force", action="store_true", help="replace --out even if minisim did not write it"
    )
    plot.add_argument("--quiet", action="store_true", help="print nothing")
    rec = sub.add_parser(
        "recover", help="write a valid .mcap from the .part file a killed run left behind"
    )
    rec.add_argument("part", type=Path, help="the FILE.mcap.part to salvage")
    rec.add_argument("--out", type=Path, help="where to write (default: FILE.mcap)")
    ins = sub.add_parser("inspect", help="summarize a trace: time, topics, behaviours, policy")
    ins.add_argument("trace", type=Path, help="an .mcap trace written by minisim run")
    rep = sub.add_parser(
        "reproduce",
        help="check the paper's claims over many seeds and readings of the model",
        description="Run the scenario over many seeds under each reading of the model "
        "(docs/reproduction.md) and check the paper's claims of Section VI against the runs: "
        "claims.json, report.md and the figures in --out.",
    )
    rep.add_argument(
        "scenario",
        type=Path,
        nargs="?",
        default=Path("scenarios/lockdown-house.toml"),
        help="scenario file (default scenarios/lockdown-house.toml)",
    )
    rep.add_argument(
        "--seeds",
        type=count_arg(1, MAX_REPRODUCE_SEEDS),
        default=20,
        help=f"seeds 0..N-1, N from 1 to {MAX_REPRODUCE_SEEDS:,} (default 20)",
    )
    rep.add_argument("--out", type=Path, help="output folder (default reports/<scenario>/)")
    add_executor(rep)
    rep.add_argument(
        "--resume", action="store_true", help="continue DIR/runs.jsonl: skip the runs there"
    )
    rep.add_argument(
        "--oracle",
        action="store_true",
        help="also find each reading's oracle (minisim oracle, 4 households x 1 day: minutes "
        "per distinct world) and report it and the learners' regret",
    )
    add_set(rep)
    rep.add_argument("--quiet", action="store_true", help="no progress bar and no table")
    rep.add_argument(
        "--duration", type=duration_arg, help="simulated time per run (default: scenario)"
    )
    rep.add_argument(
        "--readings",
        nargs="+",
        metavar="READING",
        help="which readings to run (default: "
        + ", ".join(DEFAULT_READINGS)
        + "; also: "
        + ", ".join(r for r in READINGS if r not in DEFAULT_READINGS)
        + ")",
    )
    cal = sub.add_parser(
        "calibrate",
        help="fit a scenario's open parameters to some of the paper's claims, validate on the rest",
        description="Search the free parameters of a calibration file "
        "(scenarios/calibrations/README.md) on common random numbers, choose a point, validate "
        "it on fresh households and write the calibrated scenario. Resumable: run the same "
        "command again after a stop.",
    )
    cal.add_argument("calibration", type=Path, help="calibration file (TOML)")
    cal.add_argument("--out", type=Path, help="output folder (default calibrations/<name>/)")
    cal.add_argument(
        "--scenario-out",
        type=Path,
        help="where to write the calibrated scenario (default OUT/calibrated.toml)",
    )
    add_executor(cal)
    cal.add_argument(
        "--force",
        action="store_true",
        help="replace files in the output folder even if minisim did not write them",
    )
    cal.add_argument("--verbose", action="store_true", help="print every point as it is scored")
    cal.add_argument("--quiet", action="store_true", help="no progress bar and no table")
    sch = sub.add_parser(
        "schedule",
        help="who is home when, day by day: the household a scenario describes, before a run",
        description="Draw a scenario's household as a run with the same seed meets it (jitter, "
        "Poisson arrivals, weekdays, away dates) and show it as a table, and with --plot as a "
        "picture: one row per date, a bar per person at home.",
    )
    sch.add_argument("scenario", type=Path, help="scenario file (TOML, see scenarios/README.md)")
    sch.add_argument(
        "--days", type=count_arg(1, 366), default=7, help="how many days, 1 to 366 (default 7)"
    )
    sch.add_argument(
        "--seed", type=seed_arg, default=0, help="the household of minisim run --seed (default 0)"
    )
    sch.add_argument("--plot", type=Path, metavar="PNG", help="also draw the schedule as a PNG")
    sch.add_argument(
        "--force", action="store_true", help="replace --plot even if minisim did not write it"
    )
    add_set(sch)
    sch.add_argument("--quiet", action="store_true", help="no table")
    std = sub.add_parser(
        "study",
        help="how robust is each learner to perception errors, and how far from the best? "
        "(regret curves, baselines, paired differences)",
        description="Run a study file (docs/studies.md): for every world x perception setting, "
        "the oracle and baselines on evaluation households, each learner's regret at every "
        "checkpoint, paired differences against the reference learner. Killed and rerun, it "
        "continues where it stopped.",
    )
    std.add_argument("file", type=Path, help="study file (TOML, see docs/studies.md)")
    std.add_argument(
        "--out", type=Path, help="output folder (default results/<study name>/); rerun to resume"
    )
    add_executor(std)
    std.add_argument("--plot", action="store_true", help="also draw the figures into DIR/figures/")
    std.add_argument("--quiet", action="store_true", help="no progress bar and no tables")
    swp = sub.add_parser(
        "sweep",
        help="run a sweep file: a grid of overrides x seeds, on local processes or Dask",
        description="Run every cell of a sweep file (scenarios/sweeps/README.md) for every seed, "
        "appending each run to DIR/results.jsonl as it ends.",
    )
    swp.add_argument("file", type=Path, help="sweep file (TOML, see scenarios/sweeps/README.md)")
    add_executor(swp)
    swp.add_argument("--out", type=Path, help="output folder (default sweeps/<sweep name>/)")
    swp.add_argument(
        "--resume", action="store_true", help="continue DIR/results.jsonl: skip the runs there"
    )
    swp.add_argument(
        "--trace", action="store_true", help="keep each run's MCAP trace and summary in DIR/traces/"
    )
    swp.add_argument(
        "--plot",
        action="store_true",
        help="draw the robustness curves (DIR/robustness-*.png) once every run is in",
    )
    swp.add_argument(
        "--force",
        action="store_true",
        help="replace the figures' files (--plot) even if minisim did not write them",
    )
    swp.add_argument("--quiet", action="store_true", help="no progress bar and no tables")
    evl = sub.add_parser(
        "evaluate",
        help="the value of fixed policies in a scenario, side by side, on common households",
        description="Evaluate deterministic policies on the households of seeds 0..K-1 (common "
        "random numbers): time-weighted mean wellbeing after the warm-up, paired differences.",
    )
    evl.add_argument("scenario", type=Path, help="scenario file (TOML)")
    evl.add_argument(
        "--policy",
        action="append",
        metavar="paper|hand_rule|FILE|SUMMARY.json#LEARNER",
        help="a policy to evaluate (repeatable; default: paper and hand_rule); the first is the "
        "reference of the differences",
    )
    evl.add_argument(
        "--seeds",
        type=count_arg(1, MAX_VALUE_SEEDS),
        default=8,
        help=f"households 0..K-1, K from 1 to {MAX_VALUE_SEEDS:,} (default 8)",
    )
    evl.add_argument("--duration", type=duration_arg, help="simulated time per household")
    evl.add_argument("--out", type=Path, help="JSON output (default evaluations/<scenario>.json)")
    evl.add_argument("--force", action="store_true", help="replace --out even if not minisim's")
    add_executor(evl)
    add_set(evl)
    evl.add_argument("--quiet", action="store_true", help="no table")
    orc = sub.add_parser(
        "oracle",
        help="the best fixed policy a local search with common random numbers finds",
        description="Policy-improvement local search over the 16 states' behaviours on the "
        "households of seeds 0..K-1, restarted from Fig. 7, the hand rule, --start policies and "
        "random ones; the winner is evaluated again on fresh households.",
    )
    orc.add_argument("scenario", type=Path, help="scenario file (TOML)")
    orc.add_argument(
        "--seeds",
        type=count_arg(1, MAX_SEARCH_SEEDS),
        default=4,
        help=f"search households, 1 to {MAX_SEARCH_SEEDS:,} (default 4)",
    )
    orc.add_argument(
        "--fresh-seeds",
        type=count_arg(1, MAX_VALUE_SEEDS),
        help=f"fresh households for the final value, 1 to {MAX_VALUE_SEEDS:,} (default: as many "
        "as --seeds, seeds K..)",
    )
    orc.add_argument("--duration", type=duration_arg, help="simulated time per household")
    orc.add_argument(
        "--objective",
        choices=("wellbeing", "reward"),
        default="wellbeing",
        help="what the search maximises: mean wellbeing (default) or Eq. 9 reward per hour",
    )
    orc.add_argument(
        "--start",
        action="append",
        metavar="FILE|SUMMARY.json#LEARNER",
        help="another start policy (e.g. a learner's greedy policy; repeatable)",
    )
    orc.add_argument(
        "--random-starts",
        type=count_arg(0, 100),
        default=1,
        help="random start policies, 0 to 100 (default 1)",
    )
    orc.add_argument("--seed", type=seed_arg, default=0, help="seed of the random starts")
    orc.add_argument("--out", type=Path, help="output folder (default oracles/<scenario>/)")
    orc.add_argument(
        "--force",
        action="store_true",
        help="replace DIR/oracle-*.json even if not minisim's; write into a folder of other files",
    )
    add_executor(orc)
    add_set(orc)
    orc.add_argument("--quiet", action="store_true", help="no tables and no progress")
    return parser
