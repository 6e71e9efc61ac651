"""Train a small PPO policy on the gymnasium env for a few minutes and plot its learning curve.

    pip install -e '.[rl]'          # stable-baselines3 (uses the torch already installed)
    python examples/ppo_race.py --steps 100000 --out runs/ppo
    bulletrace fly --policy examples.ppo_policy:policy --laps test_00    # fly it under the protocol

The policy sees the env's Dict observation (state, the next gate in the body frame, progress)
through Stable-Baselines3's MultiInputPolicy (its CombinedExtractor flattens each entry),
with observations and rewards normalised (VecNormalize) and actions rescaled to [-1, 1]
(the env's Box is in physical units: c m/s², body rates rad/s). The reward is the env's:
metres of progress towards the next gate, +10 per gate, -10 on a crash. Writes under --out:
``ppo_race.zip`` (the policy, Stable-Baselines3's format), ``vecnormalize.pkl`` (the observation
normalisation it needs; both are read by ``examples/ppo_policy.py``), ``learning_curve.png`` and
``curve.json`` (episode return and gates passed per bin of steps: 10k, or --steps/10 for shorter runs),
``sb3_log/progress.csv`` (Stable-Baselines3's own statistics per rollout: losses, entropy, KL).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import gymnasium as gym
import numpy as np


def make_env(seed: int):
    import bulletrace.flights.envs  # noqa: F401  (registers bulletrace/Race-v0)

    def thunk():
        env = gym.make("bulletrace/Race-v0", track="flat", max_episode_steps=600)  # 6 s at 100 Hz
        env = gym.wrappers.RescaleAction(env, -1.0, 1.0)
        env = gym.wrappers.RecordEpisodeStatistics(env)
        env.reset(seed=seed)
        return env

    return thunk


def plot_curve(table: list[dict], path: Path) -> None:
    """Mean episode return and gates passed per 10k steps."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.5, 3.6))
    steps = [r["steps"] / 1000 for r in table]
    a = ax.plot(steps, [r["mean_return"] for r in table], "o-", label="mean episode return")
    ax2 = ax.twinx()
    b = ax2.plot(steps, [r["mean_gates"] for r in table], "s--", color="tab:orange", label="mean gates passed")
    ax.set_xlabel("environment steps (thousands, 100 Hz)")
    ax.set_ylabel("return")
    ax2.set_ylabel("gates passed")
    ax.set_title("PPO on bulletrace/Race-v0 (flat), 6 s episodes")
    ax.legend(a + b, [h.get_label() for h in a + b], loc="upper left", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=type(
        "Formatter", (argparse.ArgumentDefaultsHelpFormatter, argparse.RawDescriptionHelpFormatter), {}))
    ap.add_argument("--steps", type=int, default=100_000, help="environment steps (100 Hz control)")
    ap.add_argument("--envs", type=int, default=4, help="environments stepped together")
    ap.add_argument("--seed", type=int, default=0, help="seed of PPO and of the environments' starts")
    ap.add_argument("--out", default="runs/ppo", help="output folder")
    args = ap.parse_args()
    if args.steps < 1 or args.envs < 1:
        ap.error(f"--steps and --envs: expected integers >= 1, got {args.steps} and {args.envs}")
    try:
        from stable_baselines3 import PPO
        from stable_baselines3.common.callbacks import BaseCallback
        from stable_baselines3.common.logger import configure
        from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize
    except ImportError:
        raise SystemExit("ppo_race.py: needs stable-baselines3: pip install -e '.[rl]'") from None
    from tqdm import tqdm

    class Curve(BaseCallback):
        """Episode returns and gates passed, collected from RecordEpisodeStatistics' infos; a progress bar."""

        def __init__(self, total: int):
            super().__init__()
            self.rows: list[tuple[int, float, int]] = []
            self.bar = tqdm(total=total, desc="PPO steps", unit="step")

        def _on_step(self) -> bool:
            self.bar.update(self.num_timesteps - self.bar.n)
            for info in self.locals["infos"]:
                if "episode" in info:
                    self.rows.append((self.num_timesteps, float(info["episode"]["r"]), int(info.get("next_gate", 0))))
            if self.rows:
                recent = self.rows[-20:]
                self.bar.set_postfix(ret=f"{np.mean([r[1] for r in recent]):.1f}",
                                     gates=f"{np.mean([r[2] for r in recent]):.2f}", refresh=False)
            return True

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    venv = VecNormalize(DummyVecEnv([make_env(args.seed + i) for i in range(args.envs)]), gamma=0.99)
    model = PPO("MultiInputPolicy", venv, n_steps=512, batch_size=256, learning_rate=3e-4, gamma=0.99,
                ent_coef=0.0, seed=args.seed, verbose=0, device="cpu")
    # SB3's training statistics go to the run's folder (by default it makes an empty folder in /tmp)
    model.set_logger(configure(str(out / "sb3_log"), ["csv"]))
    curve = Curve(args.steps)
    t0 = time.perf_counter()
    model.learn(total_timesteps=args.steps, callback=curve, progress_bar=False)
    curve.bar.close()
    minutes = (time.perf_counter() - t0) / 60
    model.save(out / "ppo_race")
    venv.save(str(out / "vecnormalize.pkl"))  # the observation statistics the policy was trained with
    rows = np.array(curve.rows)
    width = 10_000 if args.steps >= 100_000 else max(1, args.steps // 10)
    steps_done = int(model.num_timesteps)  # PPO rounds up to whole rollouts of n_steps × envs
    bins = np.arange(0, steps_done + width, width)
    table = []
    for lo, hi in zip(bins[:-1], bins[1:]):
        sel = rows[(rows[:, 0] >= lo) & (rows[:, 0] < hi)] if len(rows) else rows
        if len(sel):
            table.append({"steps": int(min(hi, steps_done)), "episodes": len(sel),
                          "mean_return": float(sel[:, 1].mean()), "mean_gates": float(sel[:, 2].mean())})
    (out / "curve.json").write_text(json.dumps(table, indent=1))
    plot_curve(table, out / "learning_curve.png")
    for r in table:
        print(f"{r['steps']:>8d} steps  {r['episodes']:4d} episodes  return {r['mean_return']:7.2f}  "
              f"gates {r['mean_gates']:.2f}")
    print(f"{steps_done} steps in {minutes:.1f} min; wrote {out / 'ppo_race.zip'}, {out / 'vecnormalize.pkl'}, "
          f"{out / 'learning_curve.png'}, {out / 'curve.json'}, {out / 'sb3_log'}")
    print(f"fly it under the study's protocol: PPO_DIR={out} bulletrace fly --policy examples.ppo_policy:policy")


if __name__ == "__main__":
    main()
