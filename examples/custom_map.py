"""Train SACHA on a MovingAI map of your own and evaluate it on a scenario of that map, next to the greedy baseline.

    python examples/custom_map.py                                      # the shipped random-32-32-10
    python examples/custom_map.py --map my.map --scen my-1.scen --agents 8 --timesteps 200000

Training draws new random starts and goals on the map at every episode; the evaluation plays the scenario's
instance "first --agents agents of --scen". Bare names are looked up in $SB3_SACHA_MAPS / $SB3_SACHA_SCENS,
the current folder, then the maps and scenarios shipped in the package.
"""

import argparse
from pathlib import Path

from sb3_sacha import SACHA, AgentVecEnv, POMAPFEnv
from sb3_sacha.baselines import GreedyPolicy
from sb3_sacha.envs import load_map, make_pomapf
from sb3_sacha.envs.maps import SCEN_PATH_ENV, find_scen_files
from sb3_sacha.evaluation import rollout

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--map", default="random-32-32-10", help="a .map path, or a name in $SB3_SACHA_MAPS")
parser.add_argument("--scen", default=None, help="a .scen path or name (default: the map's first scenario)")
parser.add_argument("--agents", type=int, default=8)
parser.add_argument("--timesteps", type=int, default=100_000, help="agent-steps of training")
parser.add_argument("--instances", type=int, default=4, help="training instances")
parser.add_argument("--max-steps", type=int, default=256, help="episode step limit")
parser.add_argument("--seed", type=int, default=0)
parser.add_argument("--out", default="sacha_custom_map.zip")
args = parser.parse_args()

grid = load_map(args.map)
scen = args.scen or next(iter(find_scen_files(Path(args.map).stem)), None)
if scen is None:
    parser.error(f"no scenario found for {args.map!r} in ${SCEN_PATH_ENV}; pass --scen")
train_env = AgentVecEnv([lambda: POMAPFEnv(grid, num_agents=args.agents, max_episode_steps=args.max_steps)
                         for _ in range(args.instances)])
train_env.seed(args.seed)
model = SACHA("AttnPolicy", train_env, seed=args.seed)
model.learn(args.timesteps)
model.save(args.out)


def play(policy_for) -> dict:
    """The metrics of one episode of the scenario's instance (played by the benchmark's own rollout loop)."""
    env = AgentVecEnv([lambda: make_pomapf("POMAPF-MovingAI-v0", map=args.map, scen=scen, num_agents=args.agents,
                                           max_episode_steps=args.max_steps)])
    return rollout(env, policy_for(env))[0].env_metrics


print(f"{args.map} ({grid.shape[0]}x{grid.shape[1]}), {scen}, {args.agents} agents, {model.num_timesteps} agent-steps")
for name, policy_for in (("SACHA", lambda _: model), ("greedy", GreedyPolicy)):
    metrics = play(policy_for)
    print(f"{name:>6}: success {metrics['success']}, average step {metrics['avg_step']:.1f}, "
          f"collisions {metrics['collisions']}")
