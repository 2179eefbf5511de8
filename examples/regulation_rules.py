"""Evaluate the meta-prior rules through the Gymnasium API and check them against
`torobo-sim run`.

Each rule (adaptive, graded, fixed-high, fixed-low) drives `torobo_sim/MetaPrior-<task>-v0`
through `RegulatorRule`, the regulator's own rule applied to the env's observation; the
same rule and seed are then run by the runner (`torobo_sim.run_episode`, what `torobo-sim run`
calls) and the two are compared row by row (w, E_r, excess torque). Returns use the env's
reward, -(excess torque) - 100 * prediction error, summed over the rows an action chose
(rows 1 .. steps - 1).

    python examples/regulation_rules.py --task Task1 --steps 600 --seeds 0,1
"""

import argparse
import tempfile
from pathlib import Path

import gymnasium
import numpy as np

import torobo_sim
from torobo_sim.gym import RegulatorRule
from torobo_sim.gym.meta_prior_env import meta_prior_reward

RULES = ("adaptive", "graded", "fixed-high", "fixed-low")


def through_gym(env, rule_name, seed):
    rule = RegulatorRule(env, rule_name, seed=seed)
    obs, info = env.reset(seed=seed, options={"w0": rule.w0})
    total, done = 0.0, False
    while not done:
        obs, reward, terminated, truncated, info = env.step(rule.act(obs))
        total += reward
        done = terminated or truncated
    return total, env.unwrapped.rows


def through_runner(task, model, rule_name, seed, steps, folder):
    """``task``: the env's task (a loaded ``torobo_sim.Task``), run as it is."""
    out = Path(folder) / f"{task.name}_{rule_name}_{seed}.mcap"
    torobo_sim.run_episode(task, model, policy=rule_name, seed=seed, steps=steps, out_path=out,
                           log_transforms=False)
    return torobo_sim.read_run(out, states=False).steps


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--task", default="Task1", choices=["Task1", "Task2", "Task3"])
    p.add_argument("--steps", type=int, default=600)
    p.add_argument("--seeds", default="0", help="comma-separated run seeds")
    args = p.parse_args(argv)
    seeds = [int(s) for s in args.seeds.split(",")]

    # action="log_w": the rules choose log w itself, so graded's continuous w is exact
    env = gymnasium.make(f"torobo_sim/MetaPrior-{args.task}-v0", max_steps=args.steps, action="log_w")
    base = env.unwrapped
    results = {}
    print(f"{args.task}, model {Path(base.model).name}, {args.steps} steps, seeds {seeds}")
    print(f"{'rule':11s} {'return (gym)':>13s} {'return (run)':>13s}  rows equal (w, E_r, excess torque)")
    with tempfile.TemporaryDirectory() as folder:
        for name in RULES:
            gym_returns, run_returns, equal = [], [], True
            for seed in seeds:
                total, rows = through_gym(env, name, seed)
                log = through_runner(base.task, base.model, name, seed, args.steps, folder)
                for field in ("w", "recon_error_avg", "excess_torque"):
                    equal &= bool(np.array_equal([row[field] for row in rows], log[field]))
                gym_returns.append(total)
                run_returns.append(sum(meta_prior_reward(e, q) for e, q in
                                       zip(log["excess_torque"][1:], log["pred_error"][1:])))
            results[name] = {"return_gym": float(np.mean(gym_returns)), "return_run": float(np.mean(run_returns)),
                             "rows_equal": equal}
            r = results[name]
            print(f"{name:11s} {r['return_gym']:13.1f} {r['return_run']:13.1f}  {equal}")
    env.close()
    if not all(r["rows_equal"] and np.isclose(r["return_gym"], r["return_run"], rtol=1e-12) for r in results.values()):
        raise SystemExit("the Gymnasium API and torobo-sim run disagree")
    return results


if __name__ == "__main__":
    main()
