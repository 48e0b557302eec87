"""The paper's tables as jobs: which methods to train, which match-ups to evaluate, and the
tables (markdown, CSV, LaTeX) and cross-play matrix made from the results.

A *method* is a training recipe (``sac_cnn``: ``algo=sac_cnn``; ``sac_pebs_two_step``:
``algo=sac_pebs train.schedule=two_step``; a ``_full`` suffix trains with full visibility)
at a *scale* (``smoke`` for tests, ``quick`` for a CPU, ``paper`` for a GPU or a cluster).
A *job* is one training (method x training seed) or one evaluation (a row's match-up with
one seed's players); :mod:`pebs.cli.tables` runs them as a Hydra multirun and gathers each
row's evaluations into one line: CT and SR pooled over the seeds' episodes (mean, std, 95 %
CI), the spread between training seeds (mean +- std of the per-seed means), the episodes and
seeds used, and the paper's numbers beside them (:mod:`pebs.paper`).

Rows (SPEC §6):

- **I**: RLS and the SAC baseline (``sac_method``) against static, greedy (full visibility),
  rash, the learned evader trained with full visibility and the one trained without;
- **II**: each method's pursuer against the evader it was trained with;
- **III**: each method's pursuer, and RLS and the planner (beyond the paper), against the rash evader;
- **IV**: Table III's pursuers (trained on polygons) against rash on the imported Gibson maps;
- **crossplay**: every pursuer (RLS, the planner, random, each method's) against every evader (static,
  rash, random, each method's), as an SR / CT matrix and a heatmap; a method's cells pool its
  training seeds (two methods' players meet seed k against seed k).
"""

from __future__ import annotations

import csv
import io
import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

from pebs.evaluation import pooled_summary
from pebs.paper import paper_cell, paper_row

TABLES = ("I", "II", "III", "IV", "crossplay")
ALL = "all"  # every table of TABLES in one run, the trainings shared between them
SCALES = {  # training preset, evaluation episodes, the resolution scripted-only rows are played at
    "smoke": {
        "train": ["experiment=smoke", "train.epochs=1", "train.eval_every=0"],
        "episodes": 4,
        "resolution": 64,
        "eval": ["env.pool_size=4", "env.batch_size=4"],
    },
    "quick": {"train": ["experiment=pebs_quick"], "episodes": 200, "resolution": 64, "eval": []},
    "paper": {"train": ["experiment=pebs_paper"], "episodes": 200, "resolution": 128, "eval": []},
}
METHODS = {  # method -> pebs-train overrides (on top of the scale's preset)
    "sac_pebs": ["algo=sac_pebs"],
    "sac_pebs_two_step": ["algo=sac_pebs", "train.schedule=two_step"],
    "sac_cnn": ["algo=sac_cnn"],
    "sac_cnn_rnn": ["algo=sac_cnn_rnn"],
    "sac_mlp": ["algo=sac_mlp"],
    "sac_mlp_lidar": ["algo=sac_mlp_lidar"],
    "sac_mlp_sampling": ["algo=sac_mlp_sampling"],
    "maddpg": ["algo=maddpg"],
    # beyond the paper (BEYOND_PAPER: rows of Tables III and IV; ippo in no table's rows, which
    # methods=[...] adds, e.g. table=III methods=[ippo]); a memory before the PEBS policy
    "sac_pebs_rnn": ["algo=sac_pebs_rnn"],
    "ippo": ["algo=ippo"],  # on-policy: independent PPO on the observation vector (issue 27's proof of the seam)
    # the planner as a teacher every move (DAgger): the pursuer decides every move in training
    # too, so the planner labels each of its states as it would decide there (SR vs rash 1.000
    # that way, 0.875 every 6 moves); as many moves an epoch (6 x the decisions) and the same
    # discount per move (0.99 per 6 moves) as the preset
    "sac_pebs_dagger": [
        "algo=sac_pebs",
        "train.expert_labels=true",
        "env.action_repeat=1",
        "train.frames_per_epoch=6144",
        "algo.gamma=0.99833",
    ],
    # the planner as a teacher at the preset's decisions (DAgger every 6 moves; issue 29's lever
    # 4): sac_pebs_dagger's labels without its decision interval, whose 6 x decisions a game (a
    # 600-decision horizon, and a sixth of the updates per decision) its seed 0 confounds with
    # them; the planner deciding every 6 moves captures rash in 0.875 of the games
    "sac_pebs_dagger_repeat6": ["algo=sac_pebs", "train.expert_labels=true"],
    # waypoint actions in training: the env walks each player's target along the shortest path
    # in W every move, with the controller the players then play with, so the policy learns
    # waypoints rather than straight-line targets and plays as it was trained
    "sac_pebs_waypoint": ["algo=sac_pebs", "env.steering=geodesic", "train.play_steering=geodesic"],
    # less cloning late in training (issue 29's lever 5): the planner's labels on every state made
    # the pursuer worse (sac_pebs_dagger_repeat6), so the other way: the preset's cloning weight
    # falls linearly to 0 over the last curriculum stage (epochs 150-199 of 200), the planner
    # still playing its quarter of the games, whose transitions the critic keeps learning from
    "sac_pebs_cloning_annealed": ["algo=sac_pebs", "train.imitation_anneal_from=0.75"],
    # cloning the planner harder (issue 29's lever 6): every lever that changed what is cloned or
    # when lost, and annealing it away collapsed the pursuer, so the other way: the cloning
    # weight 4 x the preset's and 3/8 of the games (not 1/4) against the experts per side, the
    # pair that lifted the two-step pursuer by +0.055 over 3 seeds (issue 17); 8 of the 32
    # sub-envs keep the learners' self-play
    "sac_pebs_cloning_harder": ["algo=sac_pebs", "algo.imitation_weight=4.0", "train.expert_share=0.375"],
    # a longer last curriculum stage (issue 29's lever 7): the strong learned pursuers fail the
    # same games, 31 of the 38 most failed on test polygons of 17-20 reflex vertices, and the
    # preset trains 50 of its 200 epochs at 20; with a stage every 30 epochs (5, 10, 15 reflex
    # for 30 each) the same 200 epochs give 110 to 20 reflex vertices, at the preset's cost.
    # Measured: 0.013 below PEBS over 3 seeds; the failures do not grow with the reflex count (152
    # of the 200 test games are on 17-20), they follow the planner's search time per polygon
    "sac_pebs_long_last_stage": ["algo=sac_pebs", "train.curriculum_every=30"],
    # twice the updates per decision (issue 29's lever 8, the one its text names next): the
    # preset updates each learner 64 times per 1024 decisions (1 update per 16), and every lever
    # that changed what is learned (labels, cloning weight and timing, memory, steering, the
    # curriculum) landed within a seed spread of PEBS; 128 updates an epoch tests whether the
    # fit, not the signal, holds it there. The same data and schedule; about twice the wall time.
    # Measured at seed 0: 0.020 below PEBS's seed 0 (0.685), the cloning term fitting the planner
    # closer on the easy stages and on the last exactly as the preset does
    "sac_pebs_more_updates": ["algo=sac_pebs", "train.updates_per_epoch=128"],
    # a policy that holds several candidate targets (issue 29's lever 9, what levers 1-8 pointed
    # to): the planner keeps a viewpoint until it reaches it, chosen among the near-best ones, so
    # its labels (a step along the path to it) in one state can point different ways, which one
    # TanhNormal averages (a step between two paths) or covers with a wide scale; a mixture of 4
    # TanhNormals (SAC's first GMM policy had 4) keeps one per candidate, and a sample (how the
    # players play) draws one. Measured over 3 seeds: 0.018 below PEBS (0.690), fitting the
    # planner no closer and putting a median 0.95 of its weight on one component
    "sac_pebs_mixture": ["algo=sac_pebs", "algo.policy_components=4"],
    # the map's viewpoints as input (issue 29's lever 10, what levers 1-9 pointed to): none of
    # them moved the cloning fit or the pursuer, and what they leave the policy to learn from
    # pixels is the planner's computation, the viewpoints' pixels of C cleared per move; the
    # pursuer's actor and critics also read the 8 best viewpoints by that score (the step towards
    # each, what it clears, how far), its own information and the map only. The evader stays
    # sac_pebs (the algo group's settings reach both sides). Measured at seed 0: 0.015 below
    # PEBS's seed 0 (0.690), fitting the planner as PEBS does; its mean target lies between the
    # candidates the planner's labels sit on
    "sac_pebs_viewpoints": ["algo=sac_pebs", "pursuer.algo=sac_pebs_viewpoints"],
    # levers 9 and 10 together (the "two of these together"): on the last curriculum
    # stage's polygons 75 % of the planner's search labels lie within 0.01 of one of the 8
    # candidate steps the viewpoint pursuer reads, the best-rate one in 40 % and a lower one in
    # the rest, so one TanhNormal can only average the candidates; the viewpoint pursuer's
    # policy a mixture of 4 TanhNormals (the evader's stays one, as in sac_pebs_viewpoints).
    # Measured over 3 seeds: PEBS's row (0.705 ± 0.024; seed 0 0.735, seed 1 0.675), each seed
    # fitting the planner closer than PEBS on the last three curriculum stages
    "sac_pebs_viewpoints_mixture": [
        "algo=sac_pebs",
        "pursuer.algo=sac_pebs_viewpoints",
        "+pursuer.params.policy_components=4",
    ],
    # the viewpoint pursuer whose policy chooses among its candidate steps (lever 12, what lever
    # 11's probe pointed to): with the steps as inputs, one TanhNormal or a mixture of 4 still put
    # the policy's mean on one in under 5 % of the last stage's states, where 75 % of the
    # planner's labels lie within 0.01 of one; its policy a mixture of 9, one component centred
    # on each of the 8 steps (a learned correction of a few hundredths) and one free. Measured
    # at seed 0: 0.720 (0.919 on the Gibson maps), fitting the planner far closer than any
    # lever (-log pi -4.65 on the last stage, PEBS -2.71), its target the best-rate step in 96 %
    # of the last stage's states (a greedy planner's rule)
    "sac_pebs_viewpoint_anchors": ["algo=sac_pebs", "pursuer.algo=sac_pebs_viewpoint_anchors"],
    # the anchored pursuer with the planner's memory of its round (lever 13, what lever 12
    # pointed to): it chooses the best-rate step in 96 % of the last stage's states, as a greedy
    # planner would, and the planner without its round memory catches rash in 0.750 of Table
    # III's games (with it in all of them, with or without lookahead); RoundMemory keeps the
    # pixels it cleared this round and each viewpoint also says what of C it clears that the
    # round never cleared, ordered as the planner chooses. Measured over 3 seeds: 0.992 ± 0.002
    # (0.989 on the Gibson maps), 1.000 against its seed 0's learned best response
    "sac_pebs_viewpoint_anchors_memory": [
        "algo=sac_pebs",
        "pursuer.algo=sac_pebs_viewpoint_anchors",
        "+pursuer.params.round_memory=true",
    ],
}
#: learned pursuers beyond the paper (issue 29: each one lever on PEBS, with the preset unchanged):
#: rows of Tables III and IV after the paper's, trained after all of the paper's trainings
BEYOND_PAPER = [
    "sac_pebs_waypoint",
    "sac_pebs_rnn",
    "sac_pebs_dagger",
    "sac_pebs_dagger_repeat6",
    "sac_pebs_cloning_annealed",
    "sac_pebs_cloning_harder",
    "sac_pebs_long_last_stage",
    "sac_pebs_more_updates",
    "sac_pebs_mixture",
    "sac_pebs_viewpoints",
    "sac_pebs_viewpoints_mixture",
    "sac_pebs_viewpoint_anchors",
    "sac_pebs_viewpoint_anchors_memory",
]
TABLE_METHODS = {  # the default rows of each table (table=all fills each with its own)
    "II": ["maddpg", "sac_mlp_lidar", "sac_mlp_sampling", "sac_cnn", "sac_cnn_rnn", "sac_pebs"],
    "III": [
        "sac_mlp",
        "sac_mlp_lidar",
        "sac_mlp_sampling",
        "sac_cnn",
        "sac_cnn_rnn",
        "maddpg",
        "sac_pebs",
        "sac_pebs_two_step",
        *BEYOND_PAPER,
    ],
    "IV": ["maddpg", "sac_cnn", "sac_pebs", *BEYOND_PAPER],
    "crossplay": ["sac_mlp", "sac_cnn", "sac_pebs"],
}
#: table=all: pebs-exploit of these pursuers (a method's: its seed-0 player)
EXPLOITED = ("rls", "planner", "sac_pebs", "sac_pebs_two_step", *BEYOND_PAPER)
FULL = "_full"  # method suffix: trained with env.full_visibility=true (Table I's rows 2 and 4)
GIBSON_IMPORT = "pebs-maps source=gibson out={map_set}"


@dataclass
class Job:
    name: str  # also its run dir's name under RUN/train or RUN/eval
    kind: str  # "train" | "eval" | "exploit" (a pebs-exploit run, in the evaluation phase)
    overrides: list[str]  # pebs-train / pebs-eval / pebs-exploit overrides


@dataclass
class Row:
    pursuer: str  # the table's name for it: a method or a scripted player
    evader: str
    full_visibility: bool
    jobs: list[str] = field(default_factory=list)  # its evaluation jobs, one per seed
    paper_pursuer: str | None = None  # the paper's name of the pursuer (None: the table's)
    table: str = ""  # the table it is a row of (I .. crossplay)


def base_method(name: str) -> str:
    """A method's name without its full-visibility suffix."""
    return name[: -len(FULL)] if name.endswith(FULL) else name


def method_overrides(method: str) -> list[str]:
    base = base_method(method)
    if base not in METHODS:
        raise ValueError(
            f"unknown method {method!r}; known methods: {', '.join(METHODS)} "
            f"(a {FULL} suffix trains with full visibility)."
        )
    return [*METHODS[base], *(["env.full_visibility=true"] if method.endswith(FULL) else [])]


def plan(
    table: str,
    scale: str,
    seeds: int,
    run: Path,
    methods: list[str] | None = None,
    sac_method: str = "sac_mlp",
    eval_seed: int = 7,
    episodes: int | None = None,
    map_set: str = "runs/maps/gibson",
) -> tuple[list[Job], list[Job], list[Row]]:
    """The training jobs, evaluation jobs and rows of ``table`` at ``scale``."""
    if table == ALL:
        return plan_all(
            scale,
            seeds,
            run,
            methods=methods,
            sac_method=sac_method,
            eval_seed=eval_seed,
            episodes=episodes,
            map_set=map_set,
        )
    if table not in TABLES:
        raise ValueError(f"unknown table {table!r}; known tables: {', '.join(TABLES)}, or {ALL} for every one.")
    if scale not in SCALES:
        raise ValueError(f"unknown scale {scale!r}; known scales: {', '.join(SCALES)}.")
    if seeds < 1:
        raise ValueError(f"seeds={seeds} must be at least 1 (training seeds 0..seeds-1).")
    s = SCALES[scale]
    run = Path(run).resolve()
    n_episodes = int(episodes or s["episodes"])
    common = [f"eval.seed={eval_seed}", "eval.progress=false", f"env.resolution={s['resolution']}", *s["eval"]]
    if table == "IV":
        if not (Path(map_set) / "index.json").exists():
            raise ValueError(
                f"Table IV plays on the imported Gibson maps, but {map_set} holds no map set; "
                f"run `{GIBSON_IMPORT.format(map_set=map_set)}` first (or set map_set=DIR)."
            )
        common += [f"env.map_set={Path(map_set).resolve()}", "env.polygon_order=sequential", "env.batch_size=62"]
        n_episodes = int(episodes or 186)  # one episode per imported map
    common.append(f"eval.episodes={n_episodes}")
    trained: dict[str, list[str]] = {}  # method -> its exported players, one per seed (RUN/players/<job>)

    def train_dirs(method):
        if method not in trained:
            method_overrides(method)  # validates the name
            trained[method] = [str(run / "players" / f"{method}_seed{k}") for k in range(seeds)]
        return trained[method]

    def side(agent, player, directory=None):
        if directory is None:
            return [f"{agent}={player}"]
        return [f"{agent}=learned", f"{agent}.checkpoint={directory}"]

    rows: list[Row] = []
    evals: list[Job] = []

    def add_row(pursuer, evader, full, sides_per_seed, paper_pursuer=None):
        row = Row(pursuer, evader, full, paper_pursuer=paper_pursuer, table=table)
        for k, sides in enumerate(sides_per_seed):
            name = f"{table}__{pursuer}__vs__{evader}{'_full' if full else ''}__seed{k}"
            visibility = ["env.full_visibility=true"] if full else []
            record = ["eval.record=1"] if k == 0 and table != "crossplay" else []  # a game for the report
            evals.append(Job(name, "eval", [*sides, *visibility, *common, *record]))
            row.jobs.append(name)
        rows.append(row)

    chosen = list(methods) if methods else TABLE_METHODS.get(table, [])
    if table in ("II", "III", "IV"):
        if table in ("III", "IV"):
            add_row("rls", "rash", False, [side("pursuer", "rls") + side("evader", "rash")])
            # beyond the paper: the pursuer that plans on its own contaminated region
            add_row("planner", "rash", False, [side("pursuer", "planner") + side("evader", "rash")])
        for method in chosen:
            dirs = train_dirs(method)
            evader = "learned" if table == "II" else "rash"
            add_row(
                method,
                evader,
                False,
                [
                    side("pursuer", None, d) + (side("evader", None, d) if table == "II" else side("evader", "rash"))
                    for d in dirs
                ],
            )
    elif table == "I":
        # the full-visibility rows (2 and 4) play the SAC players trained with full visibility
        partial, full = train_dirs(sac_method), train_dirs(sac_method + FULL)
        matchups = [
            ("static", False, partial),
            ("greedy", True, full),
            ("rash", False, partial),
            ("learned", True, full),
            ("learned", False, partial),
        ]
        for evader, vis, dirs in matchups:
            if evader == "learned":
                add_row("rls", evader, vis, [side("pursuer", "rls") + side("evader", None, d) for d in dirs], "rls")
            else:  # a scripted match-up is one job
                add_row("rls", evader, vis, [side("pursuer", "rls") + side("evader", evader)], "rls")
        for evader, vis, dirs in matchups:
            opponents = [side("evader", None, d) if evader == "learned" else side("evader", evader) for d in dirs]
            add_row(sac_method, evader, vis, [side("pursuer", None, d) + o for d, o in zip(dirs, opponents)], "sac")
    else:  # crossplay: every training seed of each method against the scripted players and,
        # seed k against seed k, against each other method's players (one job where both are scripted)
        pursuers = [("rls", None), ("planner", None), ("random", None)] + [(m, train_dirs(m)) for m in chosen]
        evaders = [("static", None), ("rash", None), ("random", None)] + [(m, train_dirs(m)) for m in chosen]
        for p_name, p_dirs in pursuers:
            for e_name, e_dirs in evaders:
                n_jobs = len(p_dirs or e_dirs or [None])
                add_row(
                    p_name,
                    e_name,
                    False,
                    [
                        side("pursuer", p_name, p_dirs and p_dirs[k]) + side("evader", e_name, e_dirs and e_dirs[k])
                        for k in range(n_jobs)
                    ],
                )
    trains = [
        Job(Path(d).name, "train", [*s["train"], *method_overrides(m), f"train.seed={k}"])
        for m, dirs in trained.items()
        for k, d in enumerate(dirs)
    ]
    return trains, evals, rows


def learned_players(job: dict) -> dict[str, str]:
    """The exported players a planned evaluation-phase job (as in ``jobs.json``) plays, by side
    (``{"pursuer": "RUN/players/<training>"}``, from its ``<side>.checkpoint=`` overrides; a
    scripted side is not in it)."""
    overrides = (o.partition("=") for o in job["overrides"])
    return {key.split(".")[0]: value for key, _, value in overrides if key.endswith(".checkpoint")}


def training_order(trains: list[Job]) -> list[Job]:
    """The paper's methods, then those beyond it (:data:`BEYOND_PAPER`, new rows that build on
    the finished paper's tables); each seed-major: every method's seed 0 before any seed 1, so a
    run stopped part-way has one seed of every row; within a seed, Table III's order with PEBS
    first (then the others)."""
    priority = ["sac_pebs", "sac_pebs_two_step", *TABLE_METHODS["III"]]

    def key(job: Job):
        method, _, seed = job.name.rpartition("_seed")
        base = base_method(method)
        rank = priority.index(base) if base in priority else len(priority)
        return base in BEYOND_PAPER, int(seed), rank, method.endswith(FULL)

    return sorted(trains, key=key)


def tables_a_subset_fills(methods: list[str] | None, sac_method: str) -> tuple[list[str], dict[str, str]]:
    """The tables ``table=all`` can fill with ``methods`` (None: every one), and for each one
    it cannot, what it needs."""
    if not methods:
        return list(TABLES), {}
    filled, missing = [], {}
    for table in TABLES:
        if table == "I":
            ok = sac_method in methods
            need = f"sac_method={sac_method} among the methods"
        else:
            ok = any(m in TABLE_METHODS[table] for m in methods)
            need = f"one of {', '.join(TABLE_METHODS[table])}"
        if ok:
            filled.append(table)
        else:
            missing[table] = need
    return filled, missing


def plan_all(
    scale: str,
    seeds: int,
    run: Path,
    methods: list[str] | None = None,
    sac_method: str = "sac_mlp",
    eval_seed: int = 7,
    episodes: int | None = None,
    map_set: str = "runs/maps/gibson",
) -> tuple[list[Job], list[Job], list[Row]]:
    """Every table's jobs in one run: each training once (a method x seed is the same job in
    every table that has it), the evaluations and rows of each table (``Row.table``).
    ``methods``: a subset (each table gets those of its own); a table none of them fills is
    left out (:func:`tables_a_subset_fills` says which and why)."""
    for method in methods or []:
        method_overrides(method)  # an unknown name lists the known ones
    tables, _ = tables_a_subset_fills(methods, sac_method)
    if not tables:
        raise ValueError(
            f"table={ALL} with methods={methods} fills no table; give at least one method of "
            f"Table III ({', '.join(TABLE_METHODS['III'])})."
        )
    trains: dict[str, Job] = {}
    evals: list[Job] = []
    rows: list[Row] = []
    for table in tables:
        chosen = None if not methods else [m for m in methods if m in TABLE_METHODS.get(table, [])]
        t, e, r = plan(
            table,
            scale,
            seeds,
            run,
            methods=chosen,
            sac_method=sac_method,
            eval_seed=eval_seed,
            episodes=episodes,
            map_set=map_set,
        )
        for job in t:
            trains.setdefault(job.name, job)
        evals += e
        rows += r
    players = set(trains)  # the trainings planned (job names)
    for pursuer in EXPLOITED:  # evaluation-phase jobs: each trains a best response, then evaluates
        if pursuer in METHODS:
            if f"{pursuer}_seed0" not in players:
                continue
            side = ["pursuer=learned", f"pursuer.checkpoint={Path(run).resolve() / 'players' / f'{pursuer}_seed0'}"]
        else:
            side = [f"pursuer={pursuer}"]
        evals.append(
            Job(
                f"exploit__{pursuer}",
                "exploit",
                [*side, f"scale={scale}", f"eval_seed={eval_seed}", *([f"episodes={episodes}"] if episodes else [])],
            )
        )
    return training_order(list(trains.values())), evals, rows


# ---------------------------------------------------------------------- results
def read_result(path: Path, episodes: int | None = None) -> dict | None:
    """An ``eval.json`` that is complete (parses, has every episode), else ``None``."""
    try:
        result = json.loads(Path(path).read_text())
        detail = result["episodes_detail"]
        if episodes is not None and len(detail) != episodes:
            return None
        if result["episodes"] != len(detail):
            return None
        return result
    except (OSError, ValueError, KeyError, TypeError):
        return None


def row_summary(row: Row, results: list[dict | None]) -> dict | None:
    """A row's pooled numbers from those of its jobs' results that are finished (``None`` when
    none is), with ``planned_seeds``, the jobs it has in all: a benchmark part-way shows each
    row over the seeds evaluated so far, and says so."""
    done = [r for r in results if r is not None]
    if not done:
        return None
    return {**pooled_summary(done), "planned_seeds": len(results)}


def paper_numbers(table: str, row: Row) -> tuple[str, str]:
    paper = (
        paper_row(table, row.paper_pursuer or row.pursuer, row.evader, row.full_visibility)
        if table in ("I", "II", "III", "IV")
        else None
    )
    if paper is None:
        return "—", "—"
    return paper_cell(paper.capture_time, paper.capture_time_std), paper_cell(
        paper.success_rate, paper.success_rate_std
    )


COLUMNS = [
    "pursuer",
    "evader",
    "visibility",
    "CT mean",
    "CT std",
    "CT CI low",
    "CT CI high",
    "SR mean",
    "SR std",
    "SR CI low",
    "SR CI high",
    "CT over seeds",
    "CT seeds std",
    "SR over seeds",
    "SR seeds std",
    "episodes",
    "seeds",
    "seeds planned",
    "SR per seed",
    "SR seeds mean CI low",
    "SR seeds mean CI high",
    "SR IQM",
    "SR IQM CI low",
    "SR IQM CI high",
    "CT seeds mean CI low",
    "CT seeds mean CI high",
    "CT IQM",
    "CT IQM CI low",
    "CT IQM CI high",
    "P(PEBS better SR)",
    "P(PEBS better SR) CI low",
    "P(PEBS better SR) CI high",
    "paper CT",
    "paper SR",
]
MIN_IMPROVEMENT_SEEDS = 2  # PEBS's training seeds evaluated before its probability of improvement is shown
REFERENCE_METHOD = "sac_pebs"  # Table III's probability of improvement: of this method's pursuer over each row's


def is_method(name: str) -> bool:
    """Whether a row's player name is a trained method (else a scripted player)."""
    return base_method(name) in METHODS


def learned_row(row: Row) -> bool:
    """A row that plays a learned player on some side: its numbers vary with the training seed."""
    return is_method(row.pursuer) or is_method(row.evader) or row.evader == "learned"


def _seed_columns(row: Row, summary: dict) -> dict:
    """rliable's mean and IQM over the row's training seeds, with stratified-bootstrap CIs
    (learned rows only: a scripted row has no training seeds)."""
    from pebs.statistics import seed_intervals

    if not learned_row(row):
        return {}
    columns = {"SR per seed": " ".join(f"{v:.3f}" for v in summary["success_rate_per_seed"])}
    for key, name in (("success_rate", "SR"), ("capture_time", "CT")):
        stats = seed_intervals(summary[f"{key}_per_seed"])
        columns.update(
            {
                f"{name} seeds mean CI low": stats["mean_ci"][0],
                f"{name} seeds mean CI high": stats["mean_ci"][1],
                f"{name} IQM": stats["iqm"],
                f"{name} IQM CI low": stats["iqm_ci"][0],
                f"{name} IQM CI high": stats["iqm_ci"][1],
            }
        )
    return columns


def table_records(table: str, rows: list[Row], summaries: list[dict | None]) -> list[dict]:
    """One record per row with every column of :data:`COLUMNS` (``None`` where not evaluated)."""
    records = []
    for row, summary in zip(rows, summaries):
        paper_ct, paper_sr = paper_numbers(table, row)
        record = {
            "pursuer": row.pursuer,
            "evader": row.evader,
            "visibility": "full" if row.full_visibility else "partial",
            "paper CT": paper_ct,
            "paper SR": paper_sr,
        }
        if summary is not None:
            record.update(
                {
                    "CT mean": summary["capture_time"],
                    "CT std": summary["capture_time_std"],
                    "CT CI low": summary["capture_time_ci95"][0],
                    "CT CI high": summary["capture_time_ci95"][1],
                    "SR mean": summary["success_rate"],
                    "SR std": summary["success_rate_std"],
                    "SR CI low": summary["success_rate_ci95"][0],
                    "SR CI high": summary["success_rate_ci95"][1],
                    "CT over seeds": summary["capture_time_over_seeds"][0],
                    "CT seeds std": summary["capture_time_over_seeds"][1],
                    "SR over seeds": summary["success_rate_over_seeds"][0],
                    "SR seeds std": summary["success_rate_over_seeds"][1],
                    "episodes": summary["episodes"],
                    "seeds": len(summary["seeds"]),
                    "seeds planned": summary.get("planned_seeds", len(summary["seeds"])),
                    **_seed_columns(row, summary),
                }
            )
        records.append({c: record.get(c) for c in COLUMNS})
    if table == "III":
        _add_improvement(rows, summaries, records)
    return records


def _add_improvement(rows: list[Row], summaries: list[dict | None], records: list[dict]) -> None:
    """Table III: the probability that PEBS's pursuer captures more than each other row's
    (rliable's probability of improvement over runs: its training seeds against theirs)."""
    from pebs.statistics import improvement

    reference = next((s for r, s in zip(rows, summaries) if r.pursuer == REFERENCE_METHOD and s), None)
    # one PEBS run against one other is a 0 or a 1 with a zero-width interval: not an estimate
    if reference is None or len(reference["success_rate_per_seed"]) < MIN_IMPROVEMENT_SEEDS:
        return
    for row, summary, record in zip(rows, summaries, records):
        if summary is None or row.pursuer == REFERENCE_METHOD:
            continue
        p, (low, high) = improvement(reference["success_rate_per_seed"], summary["success_rate_per_seed"])
        record.update({"P(PEBS better SR)": p, "P(PEBS better SR) CI low": low, "P(PEBS better SR) CI high": high})


def rank_agreement_note(table: str, rows: list[Row], records: list[dict]) -> str:
    """A line on how our SR ordering agrees with the paper's (Kendall's tau over the rows
    both report), or '' where fewer than three rows have both."""
    from pebs.statistics import rank_agreement

    ours, paper = {}, {}
    for row, record in zip(rows, records):
        reported = paper_row(table, row.paper_pursuer or row.pursuer, row.evader, row.full_visibility)
        if reported is not None and record["SR mean"] is not None:
            # a row is its match-up: Table I has five rows of each pursuer
            name = (
                row.pursuer
                if table in ("III", "IV")
                else f"{row.pursuer} vs {row.evader}" + (" (full)" if row.full_visibility else "")
            )
            ours[name], paper[name] = record["SR mean"], reported.success_rate
    agreement = rank_agreement(ours, paper)
    if agreement is None:
        return ""
    return (
        f"Rank agreement with the paper's SR ordering over the {len(agreement['methods'])} rows both report "
        f"({', '.join(agreement['methods'])}): Kendall's tau = {agreement['tau']:.2f} "
        f"(p = {agreement['p_value']:.2f}).\n"
    )


def _cells(r: dict) -> list[str]:
    if r["CT mean"] is None:
        return ["not evaluated"] * 4
    return [
        f"{r['CT mean']:.3f} ({r['CT std']:.2f}) [{r['CT CI low']:.3f}, {r['CT CI high']:.3f}]",
        f"{r['SR mean']:.3f} ({r['SR std']:.2f}) [{r['SR CI low']:.3f}, {r['SR CI high']:.3f}]",
        (
            f"{r['CT over seeds']:.3f} ± {r['CT seeds std']:.3f} / {r['SR over seeds']:.3f} ± {r['SR seeds std']:.3f}"
            if r["seeds"] > 1
            else "— (one seed)"
        ),
        f"{r['episodes']} / {r['seeds']}" + (f" of {r['seeds planned']}" if r["seeds"] < r["seeds planned"] else ""),
    ]


def _rliable_cell(r: dict) -> str:
    if r["SR IQM"] is None:
        return "—"
    return (
        f"{r['SR over seeds']:.3f} [{r['SR seeds mean CI low']:.3f}, {r['SR seeds mean CI high']:.3f}] / "
        f"{r['SR IQM']:.3f} [{r['SR IQM CI low']:.3f}, {r['SR IQM CI high']:.3f}]"
    )


def _improvement_cell(r: dict) -> str:
    if r["P(PEBS better SR)"] is None:
        return "—"
    return f"{r['P(PEBS better SR)']:.2f} [{r['P(PEBS better SR) CI low']:.2f}, {r['P(PEBS better SR) CI high']:.2f}]"


def markdown(table: str, records: list[dict], note: str = "") -> str:
    """The table as markdown; Table III also has PEBS's probability of improvement; ``note``
    (e.g. :func:`rank_agreement_note`) follows it."""
    improvement = table == "III"
    lines = [
        "| pursuer | evader | visibility | CT mean (std) [95% CI] | SR mean (std) [95% CI] "
        "| CT / SR over seeds (mean ± std) | episodes / seeds | SR over seeds: mean / IQM [95% CI] (rliable) "
        + ("| P(PEBS SR > it) [95% CI] " if improvement else "")
        + "| paper CT | paper SR |",
        "|---|---|---|---|---|---|---|---|" + ("---|" if improvement else "") + "---|---|",
    ]
    for r in records:
        cells = [r["pursuer"], r["evader"], r["visibility"], *_cells(r), _rliable_cell(r)]
        cells += [_improvement_cell(r)] if improvement else []
        lines.append("| " + " | ".join([*cells, r["paper CT"], r["paper SR"]]) + " |")
    return "\n".join(lines) + "\n" + (f"\n{note}" if note else "")


def csv_text(records: list[dict], columns: list[str] = COLUMNS) -> str:
    """``records`` as CSV with a header of ``columns`` (default: a table's :data:`COLUMNS`)."""
    out = io.StringIO()
    writer = csv.DictWriter(out, fieldnames=columns)
    writer.writeheader()
    writer.writerows(records)
    return out.getvalue()


def latex(table: str, records: list[dict]) -> str:
    def esc(text):
        return str(text).replace("_", r"\_").replace("±", r"$\pm$").replace("—", "--")

    lines = [
        r"\begin{tabular}{lllllll}",
        r"\toprule",
        r"pursuer & evader & vis. & CT mean (std) [95\% CI] & SR mean (std) [95\% CI] & paper CT & paper SR \\",
        r"\midrule",
    ]
    for r in records:
        ct, sr = _cells(r)[:2]
        lines.append(
            " & ".join(
                esc(x) for x in (r["pursuer"], r["evader"], r["visibility"], ct, sr, r["paper CT"], r["paper SR"])
            )
            + r" \\"
        )
    lines += [r"\bottomrule", r"\end{tabular}"]
    return f"% Table {table}: written by pebs-tables\n" + "\n".join(lines) + "\n"


#: tables whose rows all play the same games, compared game by game with this scripted pursuer;
#: a tables run's report shows their recorded games, and its results folder keeps only theirs
GAMES_TABLES = ("III", "IV")
GAMES_REFERENCE = "rls"
GAMES_COLUMNS = [
    "pursuer",
    "seed",
    "SR",
    f"{GAMES_REFERENCE} SR",
    "both",
    "only it",
    f"only {GAMES_REFERENCE}",
    "neither",
    "McNemar p",
]


def _captures(result: dict) -> list[tuple[str, bool]]:
    """(polygon, captured) of each episode of an ``eval.json``, in episode order."""
    return [(e["polygon"], bool(e["captured"])) for e in sorted(result["episodes_detail"], key=lambda e: e["episode"])]


def _seed_of(job_name: str) -> str:
    """The training seed a job's name ends with (``III__sac_pebs__vs__rash__seed2`` -> ``2``)."""
    return job_name.rsplit("__seed", 1)[-1]


def games_records(rows: list[Row], results: list[list[tuple[str, dict | None]]]) -> tuple[list[dict], dict | None]:
    """Each learned pursuer's training seed against :data:`GAMES_REFERENCE`, game by game.

    ``results`` holds, per row, ``(job name, eval.json or None)`` of each of its jobs. A record
    per finished learned job: the games both capture, only it, only the reference, neither, and
    McNemar's exact p on the games just one of the two captures (:func:`pebs.statistics.mcnemar_exact`).
    With them, the games no learned player captures: ``{"games", "players", "episodes",
    "reference_captures"}`` (episode indices; ``None`` if there are none to compare). Raises
    ``ValueError`` where a job played other games than the reference did (another polygon in an
    episode), which the runner never does: the comparison would be meaningless.
    """
    from pebs.statistics import mcnemar_exact

    reference = next(
        (r for row, jobs in zip(rows, results) if row.pursuer == GAMES_REFERENCE for _, r in jobs if r is not None),
        None,
    )
    if reference is None:
        return [], None
    reference_games = _captures(reference)
    records, players = [], []
    for row, jobs in zip(rows, results):
        if not is_method(row.pursuer):
            continue
        for name, result in jobs:
            if result is None:
                continue
            theirs = _captures(result)
            if [p for p, _ in theirs] != [p for p, _ in reference_games]:
                raise ValueError(
                    f"evaluation {name} played other games than {GAMES_REFERENCE}'s (its polygons differ); "
                    f"evaluate both with the same eval.seed and env settings."
                )
            won = [c for _, c in theirs]
            players.append(won)
            pairs = list(zip(won, (c for _, c in reference_games)))
            only_it, only_ref = pairs.count((True, False)), pairs.count((False, True))
            records.append(
                {
                    "pursuer": row.pursuer,
                    "seed": _seed_of(name),
                    "SR": sum(won) / len(won),
                    f"{GAMES_REFERENCE} SR": sum(c for _, c in reference_games) / len(reference_games),
                    "both": pairs.count((True, True)),
                    "only it": only_it,
                    f"only {GAMES_REFERENCE}": only_ref,
                    "neither": pairs.count((False, False)),
                    "McNemar p": mcnemar_exact(only_it, only_ref),
                }
            )
    if not players:
        return records, None
    lost = [k for k in range(len(reference_games)) if not any(won[k] for won in players)]
    hard = {
        "games": len(reference_games),
        "players": len(players),
        "episodes": lost,
        "reference_captures": [k for k in lost if reference_games[k][1]],
    }
    return records, hard


def games_markdown(table: str, records: list[dict], hard: dict | None) -> str:
    """The game-by-game comparison of :func:`games_records` as markdown."""
    games = f" {hard['games']}" if hard else ""
    lines = [
        f"Table {table}, game by game against {GAMES_REFERENCE} (every row plays the same{games} games): for each "
        f"learned pursuer's training seed, the games both capture, only it, only {GAMES_REFERENCE}, neither, and "
        "McNemar's exact p (two-sided, on the games just one of the two captures).",
        "",
        "| " + " | ".join(GAMES_COLUMNS) + " |",
        "|" + "---|" * len(GAMES_COLUMNS),
    ]
    for r in records:
        cells = [r["pursuer"], r["seed"], f"{r['SR']:.3f}", f"{r[GAMES_COLUMNS[3]]:.3f}"]
        cells += [str(r[c]) for c in GAMES_COLUMNS[4:8]] + [f"{r['McNemar p']:.3g}"]
        lines.append("| " + " | ".join(cells) + " |")
    if hard is not None:
        episodes = ", ".join(map(str, hard["episodes"])) or "none"
        lines += [
            "",
            f"Games no learned player captures (of {hard['players']}): {len(hard['episodes'])} (episodes {episodes}); "
            f"{GAMES_REFERENCE} captures {len(hard['reference_captures'])} of them.",
        ]
    return "\n".join(lines) + "\n"


def crossplay_matrices(rows: list[Row], summaries: list[dict | None]):
    """``(pursuers, evaders, SR [P][E], CT [P][E])`` (``None`` where not evaluated)."""
    pursuers = list(dict.fromkeys(r.pursuer for r in rows))
    evaders = list(dict.fromkeys(r.evader for r in rows))
    sr = [[None] * len(evaders) for _ in pursuers]
    ct = [[None] * len(evaders) for _ in pursuers]
    for row, summary in zip(rows, summaries):
        if summary is not None:
            i, j = pursuers.index(row.pursuer), evaders.index(row.evader)
            sr[i][j], ct[i][j] = summary["success_rate"], summary["capture_time"]
    return pursuers, evaders, sr, ct


def crossplay_markdown(pursuers, evaders, sr, ct) -> str:
    lines = [
        "SR / CT of each pursuer (rows) against each evader (columns); a method's cells pool its training "
        "seeds' games (two methods' players meet seed k against seed k):",
        "",
        "| pursuer \\ evader | " + " | ".join(evaders) + " |",
        "|---|" + "---|" * len(evaders),
    ]
    for i, p in enumerate(pursuers):
        cells = [("—" if sr[i][j] is None else f"{sr[i][j]:.2f} / {ct[i][j]:.2f}") for j in range(len(evaders))]
        lines.append(f"| {p} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def crossplay_heatmap(pursuers, evaders, sr, path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    values = np.array([[np.nan if v is None else v for v in line] for line in sr], dtype=float)
    fig, ax = plt.subplots(figsize=(1.1 * len(evaders) + 2.5, 0.6 * len(pursuers) + 1.8))
    image = ax.imshow(values, vmin=0, vmax=1, cmap="viridis")
    ax.set_xticks(range(len(evaders)), evaders, rotation=30, ha="right")
    ax.set_yticks(range(len(pursuers)), pursuers)
    for i in range(len(pursuers)):
        for j in range(len(evaders)):
            if not np.isnan(values[i, j]):
                ax.text(
                    j,
                    i,
                    f"{values[i, j]:.2f}",
                    ha="center",
                    va="center",
                    color="white" if values[i, j] < 0.5 else "black",
                    fontsize=8,
                )
    ax.set_xlabel("evader")
    ax.set_ylabel("pursuer")
    ax.set_title("success rate (pursuer captures the evader)")
    fig.colorbar(image, ax=ax, fraction=0.04)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def save_plan(run: Path, trains: list[Job], evals: list[Job], rows: list[Row], meta: dict) -> Path:
    from pebs.io import atomic_write_json

    path = Path(run) / "jobs.json"
    atomic_write_json(
        path,
        {
            "meta": meta,
            "train": [asdict(j) for j in trains],
            "eval": [asdict(j) for j in evals],
            "rows": [asdict(r) for r in rows],
        },
    )
    return path


def load_plan(run: Path) -> dict:
    path = Path(run) / "jobs.json"
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError) as error:
        raise ValueError(f"'{path}' is not a pebs-tables job list ({error}); run pebs-tables first.") from None


__all__ = [
    "TABLES",
    "ALL",
    "BEYOND_PAPER",
    "EXPLOITED",
    "SCALES",
    "METHODS",
    "TABLE_METHODS",
    "Job",
    "Row",
    "plan",
    "plan_all",
    "learned_players",
    "training_order",
    "tables_a_subset_fills",
    "base_method",
    "is_method",
    "learned_row",
    "read_result",
    "row_summary",
    "table_records",
    "rank_agreement_note",
    "markdown",
    "csv_text",
    "latex",
    "crossplay_matrices",
    "crossplay_markdown",
    "crossplay_heatmap",
    "save_plan",
    "load_plan",
]
