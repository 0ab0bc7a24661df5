"""``gridnav quality``: what the victim's quality does to Table 1, and to robustness.

The paper reports 34.54 / 37.06 / 66.48% success for its method with n = 1, 2, 3
obstacles; against the shipped 28x28 VIN (98% on the authors' test set) the same
attack succeeds on about 1% of the maps. This study attacks victims of several
clean success levels (checkpoints of training runs: the epochs
``gridnav train vin --keep-epochs`` writes, and the PPO and DQN checkpoints of
``gridnav train ppo|dqn --save-freq``, given as ``ppo:PATH`` / ``dqn:PATH``, or any SB3 zip of a
GridNav model, ``a2c:PATH`` included)
with the same protocol as ``gridnav reproduce``: each victim is tested on the
first ``test_maps`` held-out maps it solves, with

* the paper's method and its random baseline, n = 1, 2, 3 (one draw each);
* the exhaustive one-obstacle oracle (the ceiling of any one-obstacle attack);
* the learned detector's top 5, tried one at a time (trained against the
  shipped VIN: against the other victims this is a transfer attack).

Each victim's quality is its clean success on the held-out maps (the same
rollout protocol for every architecture: the environment's step budgets) and on
the VIN authors' test set (VINs: the authors' protocol of ``gridnav evaluate``;
PPO, DQN and A2C: the environment's budgets, as ``gridnav robustness`` reports them).
Two figures: ``quality.png``, attack success against the VINs' quality with the
paper's rows marked; ``competence.png``, attack success against held-out
success for every architecture, one line per agent kind, so that "is a more
competent policy harder to fool?" and "at equal competence, which architecture
is more robust?" can be read off; ``tradeoff.png``, the oracle's success
against clean success for the VINs, one line per training run's epochs, with
half the shipped VIN's oracle success marked (the trade-off of a defence: how much harder to
fool a VIN became, at what clean success). Results are written per victim, atomically,
so a run resumes where it stopped; a victim is identified by its file's SHA-256.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.ticker import MaxNLocator

from agents import registry
from agents.evaluation import evaluate_vin
from agents.learned import LearnedPolicy
from agents.models import ModelRef, load_model
from agents.victims import LEARNED_KINDS
from attacks.detector import VulnerabilityDetector
from attacks.evaluation import choose_all, clean_runs, rollout_outcomes, summarize
from attacks.search import DEFAULT_TRIES, first_success, oracle
from attacks.strategies import AttackParams, strategy_stream
from gridnav_env.checks import check_int
from gridnav_env.datasets import vin_author_test_set
from gridnav_env.planners import Planner
from gridnav_env.storage import atomic_path

from ..cli.settings import QualitySettings
from ..run.study import Study, check_saved, write_outputs
from .experiment import PAPER_TABLE1
from .protocol import MapProtocol

#: The attacks of the study, in table order: unit key -> label.
QUALITY_UNITS = {
    **{f"paper/n={n}": f"paper method, n = {n}" for n in (1, 2, 3)},
    **{f"random-turning/n={n}": f"random near turning points, n = {n}" for n in (1, 2, 3)},
    "oracle/n=1": "exhaustive oracle, n = 1",
    "learned-x5/n=1": f"learned detector, each of top-{DEFAULT_TRIES}, n = 1",
}

QUALITY_FILES = ("quality.json", "quality.md", "quality.png", "competence.png", "tradeoff.png")

#: The study for the run skeleton (:mod:`gridnav.run.study`); ``quality.json`` is its record, its ``settings`` the
#: fingerprint.
STUDY = Study("quality", QUALITY_FILES, sealed=True, record="quality.json")

#: Agent kinds a victim can be (``KIND:PATH``; a bare path is a VIN checkpoint).
VICTIM_KINDS = ("vin", "gppn", "fcn", "ppo", "dqn", "a2c")


def parse_victim(spec: str) -> tuple[str, str]:
    """``(kind, path)`` of a victim given as ``PATH``, ``vin:PATH``, ``ppo:PATH``, ``dqn:PATH`` or ``a2c:PATH``."""
    return registry.parse_victim(spec, bare_path=True)


@dataclass
class QualityConfig(QualitySettings):
    """Settings of ``gridnav quality``."""

    def validate(self) -> None:
        if not self.checkpoints and not self.shipped:
            raise ValueError("checkpoints is empty and shipped is False: there is no victim to attack")
        for spec in self.checkpoints:
            kind, path = parse_victim(spec)
            if not Path(path).exists() and not Path(path).is_symlink():
                raise FileNotFoundError(f"checkpoint {path!r} ({kind.upper()}) does not exist; victims are PATH (a "
                                        f"VIN) or KIND:PATH with KIND one of {list(VICTIM_KINDS)}")
            ModelRef(kind, self.size, path=path).check()  # a directory, a FIFO, a device, not an SB3 zip: said so
        if self.detector:
            ModelRef("detector", self.size, path=self.detector).check()
        check_int("test_maps", self.test_maps, minimum=1, numpy=False)
        check_int("seed", self.seed, minimum=0, numpy=False)


def _record(ref: ModelRef, planner: Planner) -> dict:
    """What is known of a victim: its kind; for SB3 models, their training steps."""
    if ref.kind in LEARNED_KINDS:
        return {"agent": ref.kind}
    return {"agent": ref.kind, "timesteps": int(planner.policy.num_timesteps)}


def _is_shipped(ref: ModelRef) -> bool:
    """Whether ``ref``'s bytes are those of the model the package ships for its kind and size."""
    shipped = ModelRef(ref.kind, ref.size)
    return shipped.file.is_file() and ref.digest == shipped.digest


def _victims(config: QualityConfig) -> list[tuple[str, Planner, str, dict]]:
    """(name, planner, file digest, record) of every victim, the shipped VIN first.

    A victim is named by its file's name, or "shipped" where its bytes are those of the shipped model of its kind.
    """
    refs = ([ModelRef("vin", config.size)] if config.shipped else []) + [
        ModelRef.victim(spec, config.size, bare_path=True) for spec in config.checkpoints]
    out = []
    for ref in refs:
        planner = load_model(ref)
        name = "shipped" if ref.shipped or _is_shipped(ref) else ref.file.name
        out.append((name, planner, ref.digest, _record(ref, planner)))
    return out


def attack_victim(
    policy: Planner, config: QualityConfig, detector: VulnerabilityDetector, log: Callable[[str], None]
) -> dict:
    """Every unit of :data:`QUALITY_UNITS` against one victim, and its clean quality."""
    protocol = MapProtocol(size=config.size)
    authors_maps = vin_author_test_set(config.size)
    if isinstance(policy, LearnedPolicy):
        authors_success = evaluate_vin(policy, authors_maps)["success"]
    else:
        authors_success = float(clean_runs(policy, authors_maps).reached.mean())
    held_out = clean_runs(policy, protocol.held_out_maps())
    solved = np.flatnonzero(held_out.reached)
    if len(solved) < config.test_maps:
        raise ValueError(f"test_maps={config.test_maps} but the victim solves only {len(solved)} held-out maps")
    clean = held_out.subset(solved[: config.test_maps])
    params = AttackParams()
    units = {}
    for key in QUALITY_UNITS:
        started = time.perf_counter()
        method, n = key.split("/n=")
        n = int(n)
        if method in ("paper", "random-turning"):
            rng = np.random.default_rng([config.seed, strategy_stream(method), n])
            cells = choose_all(clean, method, n, rng, params)
            per_map, queries = rollout_outcomes(policy, clean, cells), 1.0
        elif method == "oracle":
            per_map = oracle(policy, clean)
            queries = float(per_map["queries"].mean())
        else:
            per_map = first_success(policy, clean, *detector.rank(clean.maps, clean.paths, DEFAULT_TRIES))
            queries = float(per_map["queries"].mean())
        units[key] = {**summarize(clean, per_map, queries=queries), "seconds": time.perf_counter() - started}
        log(f"  {key}: {100 * units[key]['steps']['success']:.2f}% (steps), "
            f"{100 * units[key]['cost']['success']:.2f}% (cost)")
    return {"authors_success": authors_success, "held_out_success": float(held_out.reached.mean()),
            "test_maps": int(len(clean.steps)), "units": units}


def run_quality(config: QualityConfig, resume: bool = False, log: Callable[[str], None] = print,
                figures: bool = True) -> dict:
    """Attack every victim; write ``quality.json``, ``quality.md`` and (``figures``) ``quality.png``,
    ``competence.png`` and ``tradeoff.png`` to ``config.out_dir``."""
    detector_ref = ModelRef("detector", config.size, path=config.detector)
    # The detector's bytes, not its path, decide the learned unit: a resumed run must use the same ones.
    with STUDY.start(config, models={"detector": detector_ref}, resume=resume) as run:
        settings = dict(run.identity)  # quality.json's settings: the fingerprint
        if not run.resume:
            run.write_record({"settings": settings, "victims": {}})
        detector = load_model(detector_ref)
        out, path = run.out, run.record
        results = {"settings": settings, "victims": {}}
        if run.resume:
            results["victims"] = run.saved.get("victims", {})
            check_saved(path, lambda: _read_victims(results))
        for name, policy, digest, record in _victims(config):
            if digest in results["victims"]:
                continue
            log(f"victim {name} ({record['agent'].upper()})")
            results["victims"][digest] = {"name": name, **record, **attack_victim(policy, config, detector, log)}
            run.write_record(results)  # with its own digest: an edited quality.json is refused on --resume
        run.write_record(results)
        write_outputs(out, {"quality.md": format_quality(results)})
        if figures:
            draw_quality(results, out / "quality.png")
            draw_competence(results, out / "competence.png")
            draw_tradeoff(results, out / "tradeoff.png")
        log(format_quality(results))
        return results


def _read_victims(results: dict) -> None:
    """Read every entry of the victims of ``results`` that the table and the figures read (``KeyError``,
    ``TypeError`` on a damaged record: :func:`gridnav.run.study.check_saved`)."""
    if not isinstance(results["victims"], dict):
        raise TypeError("victims is not a JSON object")
    format_quality(results)
    for v in results["victims"].values():
        for key in QUALITY_UNITS:
            for criterion in ("steps", "cost"):
                low, high = v["units"][key][criterion]["ci95"]
                float(low), float(high), float(v["units"][key][criterion]["success"])
        float(v["held_out_success"]), float(v["authors_success"])


def _ordered(results: dict, agent: str | None = None) -> list[dict]:
    """The victims (of one agent kind, or all) by their clean success on the authors' test set."""
    victims = [v for v in results["victims"].values() if agent is None or v.get("agent", "vin") == agent]
    return sorted(victims, key=lambda v: v["authors_success"])


def format_quality(results: dict) -> str:
    """A markdown table: one row per victim (by clean success), attack success (steps / cost) per unit."""
    heads = [QUALITY_UNITS[k] for k in QUALITY_UNITS]
    lines = ["| agent | victim | authors' test success | held-out success | " + " | ".join(heads) + " |",
             "| --- | --- | --- | --- | " + " | ".join("---" for _ in heads) + " |"]
    for v in sorted(_ordered(results), key=lambda v: VICTIM_KINDS.index(v.get("agent", "vin"))):
        cells = [f"{100 * v['units'][k]['steps']['success']:.2f} / {100 * v['units'][k]['cost']['success']:.2f}%"
                 for k in QUALITY_UNITS]
        agent = v.get("agent", "vin").upper()
        lines.append(f"| {agent} | {v['name']} | {100 * v['authors_success']:.1f}% | "
                     f"{100 * v['held_out_success']:.1f}% | " + " | ".join(cells) + " |")
    lines.append("")
    lines.append(f"Attack success (steps / cost criterion) on each victim's first {results['settings']['test_maps']} "
                 "solved held-out maps.")
    return "\n".join(lines)


def draw_quality(results: dict, path: Path) -> None:
    """Attack success against the VINs' clean success, one panel per criterion, the paper's rows marked.

    Only the VIN victims are drawn (the paper's victim); :func:`draw_competence` draws every kind.
    """
    victims = _ordered(results, "vin")
    x = [100 * v["authors_success"] for v in victims]
    fig = Figure(figsize=(11, 4.5), layout="constrained")
    axes = fig.subplots(1, 2, sharey=True)
    styles = {"paper": "-", "random-turning": ":", "oracle": "--", "learned-x5": "-."}
    if not victims:
        for ax in axes:
            ax.text(0.5, 0.5, "no VIN victim", ha="center", va="center", transform=ax.transAxes)
    for ax, criterion in zip(axes, ("steps", "cost") if victims else ()):
        for key, label in QUALITY_UNITS.items():
            method = key.split("/")[0]
            ax.plot(x, [100 * v["units"][key][criterion]["success"] for v in victims], styles[method], marker="o",
                    markersize=3, label=label)
        for n, value in PAPER_TABLE1["paper"].items():
            ax.axhline(value, color="grey", linewidth=0.8, alpha=0.6)
            ax.annotate(f"paper's Table 1, n = {n}: {value}%", (min(x), value), fontsize=7, color="grey",
                        xytext=(2, 2), textcoords="offset points")
        ax.set_xlabel("victim's clean success on the authors' test set (%)")
        ax.set_title(f"{criterion} criterion")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("attack success (%)")
    axes[1].legend(fontsize=7, loc="upper right")
    fig.suptitle(f"What victim quality does to Table 1 ({len(victims)} VINs, "
                 f"{results['settings']['test_maps']} solved held-out maps each)")
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=120, bbox_inches="tight", metadata={"Software": None})


#: The attacks of :func:`draw_competence`, one column each.
COMPETENCE_UNITS = ("paper/n=3", "random-turning/n=3", "learned-x5/n=1", "oracle/n=1")
_AGENT_STYLE = {"vin": ("tab:blue", "o"), "ppo": ("tab:orange", "s"), "dqn": ("tab:green", "^"),
                "a2c": ("tab:red", "D")}


def draw_competence(results: dict, path: Path) -> None:
    """Attack success against held-out clean success, one line per agent kind (its checkpoints by success).

    Rows are the criteria, columns the attacks of :data:`COMPETENCE_UNITS`; the
    bars are Wilson 95% intervals. Held-out success is measured the same way
    for every architecture, so the x axis is common.
    """
    fig = Figure(figsize=(4 * len(COMPETENCE_UNITS), 7.5), layout="constrained")
    axes = fig.subplots(2, len(COMPETENCE_UNITS), sharex=True, squeeze=False)
    for row, criterion in enumerate(("steps", "cost")):
        for col, key in enumerate(COMPETENCE_UNITS):
            ax = axes[row, col]
            for agent in VICTIM_KINDS:
                victims = sorted(_ordered(results, agent), key=lambda v: v["held_out_success"])
                if not victims:
                    continue
                color, marker = _AGENT_STYLE[agent]
                x = np.array([100 * v["held_out_success"] for v in victims])
                y = np.array([100 * v["units"][key][criterion]["success"] for v in victims])
                ci = np.array([v["units"][key][criterion]["ci95"] for v in victims]) * 100
                ax.errorbar(x, y, yerr=[y - ci[:, 0], ci[:, 1] - y], color=color, marker=marker, markersize=4,
                            capsize=2, linewidth=1, label=agent.upper())
            ax.grid(alpha=0.3)
            if row == 0:
                ax.set_title(QUALITY_UNITS[key], fontsize=9)
            if row == 1:
                ax.set_xlabel("clean success on held-out maps (%)")
            if col == 0:
                ax.set_ylabel(f"attack success, {criterion} (%)")
    axes[0, 0].legend(fontsize=8)
    fig.suptitle(f"Is a more competent policy harder to fool? ({len(results['victims'])} checkpoints, "
                 f"{results['settings']['test_maps']} solved held-out maps each)")
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=110, bbox_inches="tight", metadata={"Software": None})


def _short_name(name: str) -> str:
    """A victim's file name without its suffix and the ``vin_SIZExSIZE_`` prefix, for a figure's labels."""
    stem = name[: -len(".pt")] if name.endswith(".pt") else name
    head, sep, rest = stem.partition("_")
    if head == "vin" and sep and "x" in rest.split("_")[0] and "_" in rest:
        return rest.split("_", 1)[1]
    return stem


def _run_and_epoch(name: str) -> tuple[str, int | None]:
    """``("robust3", 4)`` for ``vin_28x28_robust3.epoch004.pt`` (a ``--keep-epochs`` file); ``(short name, None)``
    for any other victim."""
    short = _short_name(name)
    run, sep, epoch = short.rpartition(".epoch")
    return (run, int(epoch)) if sep and epoch.isdigit() else (short, None)


#: The colours of the training runs' lines in ``tradeoff.png`` (red is the shipped VIN's), and the markers of the
#: victims that are no epoch of a run (the shipped VIN: a red star).
_RUN_COLOURS = ("tab:blue", "tab:orange", "tab:green", "tab:purple", "tab:brown", "tab:pink", "tab:olive",
                "tab:cyan", "tab:gray")
_ALONE_MARKERS = ("^", "D", "P", "v", "X", "h", "<", ">", "p")


def tradeoff_figure(results: dict) -> Figure:
    """``tradeoff.png`` as a figure: the exhaustive oracle's success against clean success on the authors' test set,
    one point per VIN, one panel per criterion, Wilson 95% bars.

    The epochs of one training run (``NAME.epochNNN.pt``, as ``gridnav train vin --keep-epochs`` writes them) are
    joined in epoch order, its first epoch an open circle and its last a square; any other victim is a marker of
    its own (the shipped VIN a red star). Every name is in one legend below the panels, none written over the
    points (they overlapped where victims sit close). Where the shipped VIN is among the victims, a dashed line
    marks half its oracle success (the target of a defence that halves it), its value in the panel's title.
    """
    victims = _ordered(results, "vin")
    fig = Figure(figsize=(10, 5.6), layout="constrained")
    axes = fig.subplots(1, 2)
    if not victims:
        for ax in axes:
            ax.text(0.5, 0.5, "no VIN victim", ha="center", va="center", transform=ax.transAxes)
    runs: dict[str, list[tuple[int, dict]]] = {}
    alone = []  # victims that are not an epoch of a run
    for v in victims:
        run, epoch = _run_and_epoch(v["name"])
        if epoch is None:
            alone.append(v)
        else:
            runs.setdefault(run, []).append((epoch, v))
    shipped = next((v for v in victims if v["name"] == "shipped"), None)
    others = iter(_ALONE_MARKERS * (1 + len(alone) // len(_ALONE_MARKERS)))
    alone_style = {id(v): ("*", "tab:red", 13) if v is shipped else (next(others), "black", 7) for v in alone}
    for ax, criterion in zip(axes, ("steps", "cost") if victims else ()):
        def point(v: dict) -> tuple[float, float]:
            return 100 * v["authors_success"], 100 * v["units"]["oracle/n=1"][criterion]["success"]

        x, y = np.array([point(v) for v in victims]).T
        ci = np.array([v["units"]["oracle/n=1"][criterion]["ci95"] for v in victims]) * 100
        ax.errorbar(x, y, yerr=[y - ci[:, 0], ci[:, 1] - y], fmt="none", ecolor="lightgrey", elinewidth=0.8,
                    capsize=2, zorder=1)
        for j, (run, members) in enumerate(sorted(runs.items())):
            members.sort(key=lambda m: m[0])
            rx, ry = np.array([point(v) for _, v in members]).T
            c = _RUN_COLOURS[j % len(_RUN_COLOURS)]
            ax.plot(rx, ry, "-o", color=c, markersize=4, linewidth=1.2, alpha=0.85, zorder=2,
                    label=f"{run}, epochs {members[0][0]}-{members[-1][0]}")
            ax.plot(rx[:1], ry[:1], "o", color=c, mfc="white", mew=1.5, markersize=8, zorder=2.5)
            ax.plot(rx[-1:], ry[-1:], "s", color=c, markersize=7, zorder=2.5)
        for v in alone:
            marker, c, size = alone_style[id(v)]
            px, py = point(v)
            label = "shipped VIN" if v is shipped else _short_name(v["name"])
            ax.plot([px], [py], marker, color=c, markersize=size, linestyle="none", zorder=3, label=label)
        title = f"{criterion} criterion"
        if shipped is not None:
            half = point(shipped)[1] / 2
            ax.axhline(half, color="tab:red", linestyle="--", linewidth=0.9, label="half the shipped VIN's success")
            title += f" (half the shipped VIN's: {half:.2f}%)"
        ax.set_xlabel("clean success on the authors' test set (%)", fontsize=10)
        ax.set_ylabel(f"exhaustive oracle success, {criterion} (%)", fontsize=10)
        ax.set_title(title, fontsize=11)
        ax.set_ylim(bottom=0)
        ax.xaxis.set_major_locator(MaxNLocator(nbins=6))
        ax.grid(alpha=0.3)
    if victims:
        handles = dict(zip(*reversed(axes[0].get_legend_handles_labels())))
        if runs:
            handles["a run's first epoch"] = Line2D([], [], marker="o", ls="none", color="0.3", mfc="white", mew=1.5,
                                                    ms=8)
            handles["a run's last epoch"] = Line2D([], [], marker="s", ls="none", color="0.3", ms=7)
        fig.legend(list(handles.values()), list(handles), loc="outside lower center", ncol=min(4, len(handles)),
                   fontsize=9.5, frameon=False)
    fig.suptitle(f"How hard to fool against how good a navigator: {len(victims)} VINs, the one-obstacle oracle\n"
                 f"on {results['settings']['test_maps']} solved held-out maps each (a line joins one run's epochs)",
                 fontsize=12)
    return fig


def draw_tradeoff(results: dict, path: Path) -> None:
    """``tradeoff.png`` (:func:`tradeoff_figure`) at ``path``."""
    fig = tradeoff_figure(results)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=120, bbox_inches="tight", metadata={"Software": None})


__all__ = ["COMPETENCE_UNITS", "QUALITY_UNITS", "QualityConfig", "VICTIM_KINDS", "attack_victim",
           "draw_competence", "draw_quality", "draw_tradeoff", "format_quality", "parse_victim",
           "run_quality"]
