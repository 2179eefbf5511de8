"""Train a meta-prior policy with Stable-Baselines3's PPO on `torobo_sim/MetaPrior-Task1-v0`:
the normalised action in [-1, 1] (log w between log w_L and log w_H), float32 spaces.

    pip install stable-baselines3==2.9.2
    python examples/train_ppo.py --steps 2048 --out runs/ppo_task1.zip
"""

import argparse
import warnings

import gymnasium
import numpy as np
import torch

import torobo_sim.gym  # noqa: F401  (registers the ids)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--task", default="Task1")
    p.add_argument("--steps", type=int, default=2048, help="PPO environment steps in all")
    p.add_argument("--n-steps", type=int, default=2048, help="steps per PPO update (rollout length)")
    p.add_argument("--episode", type=int, default=300, help="network steps per episode")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default=None, help="save the trained policy here (.zip)")
    args = p.parse_args(argv)

    from stable_baselines3 import PPO
    from stable_baselines3.common.env_checker import check_env

    torch.set_num_threads(1)
    env = gymnasium.make(f"torobo_sim/MetaPrior-{args.task}-v0", max_steps=args.episode, dtype=np.float32)
    with warnings.catch_warnings(record=True) as caught:  # SB3's own checker: no warning about the action space
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    action_warnings = [str(w.message) for w in caught if "action" in str(w.message).lower()]
    for message in action_warnings:
        print("warning:", message)
    model = PPO("MlpPolicy", env, n_steps=args.n_steps, batch_size=min(64, args.n_steps), seed=args.seed,
                device="cpu", verbose=0)
    model.learn(total_timesteps=args.steps)
    if args.out:
        model.save(args.out)
    obs, _ = env.reset(seed=args.seed + 1000)
    action, _ = model.predict(obs, deterministic=True)
    print(f"{model.num_timesteps} PPO steps on {env.spec.id}; action space {env.action_space}; "
          f"first deterministic action {float(action[0]):+.3f}")
    return {"timesteps": model.num_timesteps, "action_warnings": action_warnings, "action": action}


if __name__ == "__main__":
    main()
