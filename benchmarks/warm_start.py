"""Crowd-scale training with a planner warm start: DAgger cloning of PIBT, resumable across sittings.

    python benchmarks/warm_start.py --out benchmarks/runs/sacha_warm_start --hours 2.5 --schedule 6000000
    python benchmarks/warm_start.py --out benchmarks/runs/sacha_warm_start --hours 2.5   # resumes the checkpoint
    python benchmarks/warm_start.py --out RUN --init sacha --expert pibt_swap --pool warehouse --beta 0.3 --hours 1
    python benchmarks/warm_start.py --out RUN --init sacha --teacher sacha --pool mixed --beta 0.2 --learning-rate 1e-4
    python benchmarks/warm_start.py --out RUN --init sacha --teacher sacha --teacher-on rooms --expert pibt_swap \
        --pool mixed --beta 0.2 --learning-rate 1e-4
    python benchmarks/warm_start.py --out RUN --init sacha --teacher sacha --pool mixed --planted-pairs 4 --beta 0.2 \
        --learning-rate 1e-4

The third form continues DAgger from a trained model (a zip or a shipped model's name) with another expert, here
PIBT with LaCAM*'s swap operation; the expert's share is then the constant ``--beta``. The last one takes a trained
model itself, frozen and executed through ``--teacher-shield`` (``ShieldedTeacher``), as the expert: the recipe of the
shipped ``sacha``'s last phase (30 minutes: ``--hours 0.5``). With ``--teacher-on rooms`` the teacher labels only the
pool's generated room maps and ``--expert`` the other instances (``PerInstanceExpert``). A new actor has the
``compact`` widths unless ``--preset paper`` asks for the authors' (on the GPU when torch sees one).

The training task is a fixed pool of instances (random 32 x 32 and 64 x 64 maps of density 0.1-0.2 and the
MovingAI warehouse map, 16-64 agents, random starts and goals at every episode; ``TASK_POOL``; ``--pool`` names
others, e.g. ``rooms``: generated maps of rooms and doorways beside the warehouse, ``doorways``, where such maps
hold five of the eight instances, and ``mixed``, those five beside the warehouse four times); ``--planted-pairs N``
starts N pairs of every episode's agents face to face in narrow passages (``PlantedSwaps``, beyond the paper). Every
``--checkpoint-minutes`` the model (policy, optimisers, ``pretrain_timesteps``) is saved to ``OUT/checkpoint.zip``
and one line is appended to ``OUT/progress.csv`` (wall-clock seconds, agent-steps, expert share, loss, accuracy,
training success rate). Running the command again resumes from the checkpoint and continues the same schedule.
"""

from __future__ import annotations

import time
from functools import partial
from pathlib import Path

import numpy as np
from sittings import SittingCallback, append_row, open_sitting, save_checkpoint, sitting_heuristic_norm, sitting_parser

from sb3_sacha import SACHA, AgentVecEnv
from sb3_sacha.envs import POMAPFEnv
from sb3_sacha.envs.config import HEURISTIC_NORMS
from sb3_sacha.envs.jams import PlantedSwaps
from sb3_sacha.envs.samplers import RandomGridSampler, RoomMapSampler
from sb3_sacha.evaluation.policies import SHIELDS
from sb3_sacha.sacha.imitation import (
    EXPERTS,
    LABEL_RULES,
    DAggerSettings,
    Expert,
    FrozenTeacher,
    PerInstanceExpert,
    ShieldedTeacher,
    make_expert,
)
from sb3_sacha.sacha.policies import PRESETS

#: (map, density or None for a MovingAI map, agents, step limit) of every instance of the training pool
TASK_POOL: list[tuple[str | int, float | None, int, int]] = [
    (32, 0.10, 32, 256),
    (32, 0.20, 48, 256),
    (32, 0.10, 64, 256),
    (32, 0.20, 16, 256),
    (32, 0.15, 40, 256),
    (64, 0.15, 64, 256),
    ("warehouse-10-20-10-2-1", None, 32, 512),
    ("warehouse-10-20-10-2-1", None, 64, 512),
]
#: a pool weighted towards the warehouse crowd, where PIBT itself fails: four of its eight instances are the warehouse
#: with 64 agents (256 of its 464 agent rows), with one of 32 agents and three random-map crowds kept against forgetting
WAREHOUSE_POOL: list[tuple[str | int, float | None, int, int]] = [
    (32, 0.10, 64, 256),
    (32, 0.20, 48, 256),
    (64, 0.15, 64, 256),
    ("warehouse-10-20-10-2-1", None, 32, 512),
    *[("warehouse-10-20-10-2-1", None, 64, 512)] * 4,
]
#: a pool of crowds in narrow passages: generated maps of rooms and doorways (:class:`RoomMapSampler`, like the game
#: map den312d, which it does not contain), the warehouse, and two random-map crowds, 64 agents each
ROOMS_POOL: list[tuple[str | int | RoomMapSampler, float | None, int, int]] = [
    *[(RoomMapSampler((64, 64)), None, 64, 512)] * 2,
    (RoomMapSampler((81, 65)), None, 64, 512),
    *[("warehouse-10-20-10-2-1", None, 64, 512)] * 3,
    (32, 0.10, 64, 256),
    (64, 0.15, 64, 256),
]
#: a pool weighted towards crowds at doorways: five of its eight instances are generated room maps (64 x 64, 81 x 65
#: and 96 x 96, 320 of its 512 agent rows), with the warehouse twice and a random-map crowd kept against forgetting
DOORWAYS_POOL: list[tuple[str | int | RoomMapSampler, float | None, int, int]] = [
    *[(RoomMapSampler((64, 64)), None, 64, 512)] * 2,
    *[(RoomMapSampler((81, 65)), None, 64, 512)] * 2,
    (RoomMapSampler((96, 96)), None, 64, 512),
    *[("warehouse-10-20-10-2-1", None, 64, 512)] * 2,
    (32, 0.10, 64, 256),
]
#: the doorways pool's room maps beside the warehouse's share of the rooms pool: twelve instances, five generated room
#: maps (320 of its 752 agent rows), the warehouse four times (256 rows, about the rooms pool's share) and three
#: random-map crowds (176 rows), so that neither the doorway crowds nor the warehouse is traded for the other
MIXED_POOL: list[tuple[str | int | RoomMapSampler, float | None, int, int]] = [
    *DOORWAYS_POOL[:5],
    *[("warehouse-10-20-10-2-1", None, 64, 512)] * 4,
    (32, 0.10, 64, 256),
    (32, 0.20, 48, 256),
    (64, 0.15, 64, 256),
]
#: the training pools by name (``--pool`` of ``rl_from_clone.py``)
POOLS = {"crowd": TASK_POOL, "warehouse": WAREHOUSE_POOL, "rooms": ROOMS_POOL, "doorways": DOORWAYS_POOL, "mixed": MIXED_POOL}
#: the instances ``--teacher`` labels (``--teacher-on``): all, or the generated room maps, ``--expert`` the rest
TEACHER_ON = ("all", "rooms")
#: the labels of the instances ``--teacher`` leaves (``--elsewhere``): ``--expert``'s, or the teacher's own (an anchor)
ELSEWHERE = ("expert", "anchor")
FIELDS = ("wall_s", "agent_steps", "beta", "loss", "accuracy", "train_success", "episodes")


def make_env(seed: int, hurl_lambda: float = 0.1, pool: str = "crowd", heuristic_norm: str = "relative",
             num_neighbors: int = 3, planted_pairs: int = 0) -> AgentVecEnv:
    """The AgentVecEnv of the pool named ``pool`` (:data:`POOLS`), seeded; ``hurl_lambda`` is Eq. 1's lambda (1: no
    shaping), ``heuristic_norm`` the observation's heuristic channel (docs/environment.md), ``num_neighbors`` its
    slots K (the paper's 3; 1: the agent's own heuristic only), ``planted_pairs`` the pairs of agents every episode
    starts face to face in narrow passages (:class:`PlantedSwaps`; 0: uniform starts and goals)."""
    sampler = PlantedSwaps(planted_pairs) if planted_pairs else None

    def builder(task: tuple[str | int | RoomMapSampler, float | None, int, int]):
        source, density, agents, limit = task
        grid = RandomGridSampler(int(source), density) if density is not None else source  # type: ignore[arg-type]
        return lambda: POMAPFEnv(grid, num_agents=agents, max_episode_steps=limit, hurl_lambda=hurl_lambda,
                                 heuristic_norm=heuristic_norm, num_neighbors=num_neighbors, instance_sampler=sampler)

    if pool not in POOLS:
        raise ValueError(f"pool {pool!r}: expected one of {sorted(POOLS)}")
    venv = AgentVecEnv([builder(task) for task in POOLS[pool]])
    venv.seed(seed)
    return venv


def new_actor_kwargs(preset: str | None) -> dict:
    """The ``policy_kwargs`` of a new actor: the network widths ``preset`` (:data:`PRESETS`; ``"compact"`` when None)
    and the shipped models' recipe of one memory per agent (the library's default is now per slot)."""
    return {"preset": preset or "compact", "features_extractor_kwargs": {"slot_memory": "own_slot"}}


def check_preset(given: str | None, init: str | None, resumed: SACHA | None) -> str | None:
    """Why ``--preset given`` cannot apply to this sitting (None when it can): a model continued, with ``--init`` or
    from the run's checkpoint, keeps the widths it was trained with."""
    if given is None:
        return None
    if init:
        return f"--preset {given}: --init's model keeps the widths it was trained with"
    if resumed is not None and resumed.policy.preset != given:
        return f"--preset {given}: the run's checkpoint has the {resumed.policy.preset!r} widths"
    return None


class Progress(SittingCallback):
    """Checkpoint and one CSV line every ``interval_s`` seconds of wall clock; stop at ``deadline``."""

    def checkpoint(self, now: float) -> None:
        history = self.locals["history"]
        row = {
            "wall_s": self.wall(now),
            "agent_steps": self.model.pretrain_timesteps,
            "beta": round(float(self.locals["beta"]), 4),
            "loss": round(float(np.mean(history["loss"][-400:])), 4),
            "accuracy": round(float(np.mean(history["accuracy"][-400:])), 4),
            "train_success": round(float(np.mean(history["success"][-50:])), 4) if history["success"] else "",
            "episodes": len(history["success"]),
        }
        save_checkpoint(self.model, self.out, row["wall_s"])
        append_row(self.out / "progress.csv", FIELDS, row)
        if history.get("widened"):  # --labels outcome_equivalent: the rows given more than one right action
            print(f"wall_s={row['wall_s']:.0f} rows with a widened label {np.mean(history['widened'][-400:]):.4f}", flush=True)


def main() -> None:
    parser = sitting_parser(__doc__)
    parser.add_argument("--schedule", type=int, default=6_000_000, help="agent-steps over which beta anneals 1 -> 0.2")
    parser.add_argument("--expert", default="pibt", choices=EXPERTS, help="the planner cloned (every sitting)")
    parser.add_argument("--pool", default="crowd", choices=sorted(POOLS), help="the training pool (every sitting)")
    parser.add_argument("--init", help="first sitting: continue from this model (a zip or a shipped model's name) "
                                       "instead of a new actor; the expert's share is then the constant --beta")
    parser.add_argument("--beta", type=float, default=None, help="a constant expert's share (needed with --init)")
    parser.add_argument("--learning-rate", type=float, default=3e-4, help="Adam's rate of the actor")
    parser.add_argument("--heuristic-norm", default=None, choices=HEURISTIC_NORMS,
                        help="the heuristic channel of the observation (docs/environment.md; default: the one the "
                             "checkpoint or --init records, relative for a new actor)")
    parser.add_argument("--reobserve", action="store_true",
                        help="first sitting with --init: continue its actor under --heuristic-norm although it was "
                             "trained with another observation variant of the same shape (e.g. to learn the priority "
                             "marks of relative_distance_priority)")
    parser.add_argument("--teacher", help="instead of --expert: this model (a zip or a shipped model's name), frozen, "
                                          "executed through --teacher-shield (ShieldedTeacher; every sitting)")
    parser.add_argument("--teacher-shield", default="pibt_swap_patient_eager", choices=SHIELDS,
                        help="the shield of --teacher")
    parser.add_argument("--teacher-on", default="all", choices=TEACHER_ON,
                        help="the instances --teacher labels: all, or the generated room maps only (rooms), --expert "
                             "labelling the others (PerInstanceExpert)")
    parser.add_argument("--elsewhere", default="expert", choices=ELSEWHERE,
                        help="with --teacher-on rooms, the labels of the other instances: --expert's, or the teacher's "
                             "own sampled actions unshielded (anchor: FrozenTeacher, keeping the policy as it was there)")
    parser.add_argument("--num-neighbors", type=int, default=3, choices=(1, 2, 3),
                        help="the observation's slots K, the agent's own included (every sitting; the paper's 3, "
                             "1 for the ablation of the neighbours' heuristic maps)")
    parser.add_argument("--labels", default="expert", choices=LABEL_RULES,
                        help="a row's label: the expert's action, or every action with the same outcome "
                             "(outcome_equivalent: an agent kept behind a kept agent may push towards its goal)")
    parser.add_argument("--planted-pairs", type=int, default=0, metavar="N",
                        help="every episode plants N pairs of agents face to face in narrow passages (PlantedSwaps; "
                             "every sitting; default 0: uniform starts and goals)")
    parser.add_argument("--preset", default=None, choices=sorted(PRESETS),
                        help="a new actor's network widths (policies.PRESETS; default compact; paper: the authors' "
                             "widths, about 50 x slower a forward pass on a CPU, for a GPU)")
    args = parser.parse_args()
    if args.init and args.beta is None:
        parser.error("--init needs --beta: the schedule of --schedule starts from a new actor")
    if args.teacher_on != "all" and not args.teacher:
        parser.error("--teacher-on needs --teacher")
    if args.elsewhere != "expert" and args.teacher_on == "all":
        parser.error("--elsewhere needs --teacher-on rooms")
    if args.planted_pairs < 0:
        parser.error(f"--planted-pairs must be >= 0, got {args.planted_pairs}")
    if args.reobserve and not (args.init and args.heuristic_norm):
        parser.error("--reobserve needs --init and --heuristic-norm")
    if (problem := check_preset(args.preset, args.init, None)) is not None:
        parser.error(problem)
    try:
        init = resolve_model(args.init) if args.init else None
    except ValueError as error:
        parser.error(f"--init: {error}")
    try:
        teacher_path = resolve_model(args.teacher) if args.teacher else None
    except ValueError as error:
        parser.error(f"--teacher: {error}")
    norm = sitting_heuristic_norm(args.heuristic_norm, args.out, init)
    print(f"heuristic_norm {norm}", flush=True)
    checkpoint, venv, model = open_sitting(args, partial(make_env, pool=args.pool, heuristic_norm=norm,
                                                         num_neighbors=args.num_neighbors,
                                                         planted_pairs=args.planted_pairs))
    if (problem := check_preset(args.preset, None, model)) is not None:
        parser.error(problem)
    if model is not None:
        print(f"resuming {checkpoint} at {model.pretrain_timesteps} agent-steps", flush=True)
    elif args.init:
        relabel = {"heuristic_norm": norm} if args.reobserve else None  # the model then records the new variant
        model = SACHA.load(init, env=venv, custom_objects=relabel)
        print(f"continuing {args.init} at {model.pretrain_timesteps} agent-steps of DAgger", flush=True)
    else:
        model = SACHA(args.policy, venv, seed=args.seed, policy_kwargs=new_actor_kwargs(args.preset))
        print(f"a new {args.policy} of the {model.policy.preset!r} widths on {model.device}", flush=True)
    wall_offset = float(getattr(model, "wall_clock_s", 0.0))
    deadline = time.time() + args.hours * 3600
    progress = Progress(args.out, args.checkpoint_minutes * 60, deadline, wall_offset)
    if args.beta is not None:
        settings = DAggerSettings(batch_size=720, beta_start=args.beta, beta_end=args.beta, learning_rate=args.learning_rate,
                                  labels=args.labels)
        schedule = None
    else:
        settings = DAggerSettings(batch_size=720, learning_rate=args.learning_rate, labels=args.labels)
        schedule = args.schedule
    expert: str | Expert = args.expert
    if teacher_path is not None:
        teacher = SACHA.load(teacher_path, env=venv)
        expert = ShieldedTeacher(teacher, venv, shield=args.teacher_shield, seed=args.seed)
        print(f"teacher {args.teacher} through {args.teacher_shield}", flush=True)
        if args.teacher_on == "rooms":
            others = FrozenTeacher(teacher) if args.elsewhere == "anchor" else make_expert(args.expert, venv, args.seed)
            expert = teacher_on_rooms(venv, args.pool, expert, others)
            print(f"the teacher labels instances {np.flatnonzero(expert.instance_expert == 0).tolist()}, "
                  f"{'itself unshielded' if args.elsewhere == 'anchor' else args.expert} the others", flush=True)
    model.pretrain(10**12, expert=expert, settings=settings, callback=progress, schedule_timesteps=schedule,
                   log_interval=10**9)


def teacher_on_rooms(venv: AgentVecEnv, pool: str, teacher: Expert, planner: Expert) -> PerInstanceExpert:
    """The expert that labels the pool's generated room maps with ``teacher`` and its other instances with ``planner``."""
    rooms = [isinstance(task[0], RoomMapSampler) for task in POOLS[pool]]
    if not any(rooms):
        raise ValueError(f"--teacher-on rooms: the pool {pool!r} has no generated room maps")
    return PerInstanceExpert(venv, [teacher, planner], [0 if room else 1 for room in rooms])


def resolve_model(name: str) -> str:
    """The path of a model zip, or of the shipped model named ``name``."""
    from sb3_sacha.pretrained import pretrained_path

    return name if Path(name).is_file() else str(pretrained_path(name))


if __name__ == "__main__":
    main()
