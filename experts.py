"""The toy's scripted experts, their demonstrations, and `TOY`, the suite `train_toy.py` drives.

Reading order: right after `toy_env.py`, whose tasks these experts solve. Each expert is a
waypoint script with a speed limit and Gaussian action noise (ACT / ibc style): it commands
target positions a PD lag ahead of the agent, goes around the block to push it, passes the
detour's obstacle on a side drawn per episode (the multimodal demonstrations) and, on the
fork, reads the cue only at the junction. Demonstrations are the first successful episodes
from a seed on; `ToySuite` bundles the environment and the experts into what training and
evaluation need of a benchmark (`benchmarks/pointmaze.py` defines the same for a maze).
"""

from __future__ import annotations

import numpy as np

from toy_env import (ACT_DIM, AGENT_R, AGENT_XY, BLOCK_HALF, CUE_SHIFT, FORK_SPEED, GOAL_TOL, KD, KP, OBS_DIM,
                     OBSTACLE_R, SIZE, TASKS, Episode, ToyEnv, make)

# ---------------------------------------------------------------------------------------
# Scripted experts and their demonstrations
# ---------------------------------------------------------------------------------------


def _clip_step(vec: np.ndarray, max_len: float) -> np.ndarray:
    n = np.linalg.norm(vec)
    return vec if n <= max_len else vec * (max_len / n)


def _via(start: np.ndarray, end: np.ndarray, center: np.ndarray, clearance: float,
         side: float | None = None) -> np.ndarray:
    """The next waypoint from start to end that keeps `clearance` from a disc at `center`."""
    seg = end - start
    t = np.clip(np.dot(center - start, seg) / max(np.dot(seg, seg), 1e-9), 0.0, 1.0)
    if np.linalg.norm(start + t * seg - center) >= clearance or t in (0.0, 1.0):
        return end
    normal = np.array([-seg[1], seg[0]]) / max(np.linalg.norm(seg), 1e-9)
    if side is None:
        side = 1.0 if np.dot(start - center, normal) >= 0 else -1.0
    return center + side * normal * (clearance + 2.0)


class ScriptedExpert:
    """Waypoint experts with a speed limit and Gaussian action noise (ACT / ibc style)."""

    def __init__(self, task: str, rng: np.random.Generator, speed: float = 40.0, noise: float = 0.3):
        self.task, self.rng, self.noise = task, rng, noise
        self.step_len = speed * KD / KP  # the PD lag at a steady `speed` (cm/s): lead by that much
        self.side = rng.choice([-1.0, 1.0])  # the detour's mode: pass left or right

    def _goto(self, agent: np.ndarray, point: np.ndarray, step_len: float | None = None) -> np.ndarray:
        return agent + _clip_step(point - agent, self.step_len if step_len is None else step_len)

    def _push(self, s) -> np.ndarray:
        agent, block, goal = s["agent"], s["block"], s["goal"]
        u = (goal - block) / max(np.linalg.norm(goal - block), 1e-9)
        reach = AGENT_R + BLOCK_HALF / max(abs(u[1]), 0.7)  # centre to bottom face along u, + agent
        behind = block - u * (reach + 1.0)
        along = np.dot(agent - block, u)
        lateral = np.linalg.norm(agent - block - along * u)
        if along > -reach + 1.0:  # beside or in front of the block: go around it to `behind`
            return self._goto(agent, _via(agent, behind, block, AGENT_R + 1.5 * BLOCK_HALF))
        # Behind it: blend smoothly from lining up (far off the line) to pushing (on the line).
        w = np.clip(1.0 - lateral / 4.0, 0.0, 1.0)
        push = block - u * (reach - 1.5) + u * self.step_len
        return self._goto(agent, w * push + (1 - w) * behind)

    def act(self, env: ToyEnv) -> np.ndarray:
        s = env.state()
        agent = s["agent"]
        if self.task == "reach":
            target = self._goto(agent, s["goal"])
        elif self.task == "fork":  # up to just below the junction, then along the arm to the goal
            if agent[1] < s["aux"][1] - 5.0:
                target = self._goto(agent, s["aux"], FORK_SPEED * KD / KP)
            else:
                target = self._goto(agent, s["goal"])
        elif self.task == "detour":
            target = self._goto(agent, _via(agent, s["goal"], s["aux"], OBSTACLE_R + AGENT_R + 1, self.side))
        elif self.task == "push" or np.linalg.norm(s["block"] - s["goal"]) >= GOAL_TOL / 2:
            target = self._push(s)
        else:  # push-park, block delivered: go around it to the parking spot
            target = self._goto(agent, _via(agent, s["aux"], s["block"], AGENT_R + 1.5 * BLOCK_HALF + 2))
        target = target + self.rng.normal(0.0, self.noise, 2)
        return np.clip(target / (SIZE / 2) - 1.0, -1.0, 1.0).astype(np.float32)


def roll_out_expert(env, expert, seed: int) -> tuple[Episode, bool]:
    """Episode `seed` of `env` (a toy or a maze environment) driven by `expert.act(env)`, which
    reads the env's current state; returns the episode and its success."""
    obs, info = env.reset(seed=seed)
    observations, actions = [], []
    terminated = truncated = False
    while not (terminated or truncated):
        action = expert.act(env)
        observations.append(obs)
        actions.append(action)
        obs, _, terminated, truncated, info = env.step(action)
    success = bool(info["is_success"])
    return Episode(np.stack(observations), np.stack(actions), seed, truncated and not success), success


def run_expert(task: str, seed: int) -> tuple[Episode, bool]:
    """Roll out the scripted expert on the episode `seed`; returns the episode and its success."""
    return roll_out_expert(make(task), ScriptedExpert(task, np.random.default_rng([seed, 7])), seed)


def attempts_for(n_episodes: int) -> int:
    """The most episode seeds `successful_episodes` tries for `n_episodes` successes."""
    return 3 * n_episodes + 11


class DemonstrationError(ValueError):
    """The expert failed too often to give the demonstrations asked for."""


def successful_episodes(run, n_episodes: int, seed: int, task: str) -> list[Episode]:
    """The first `n_episodes` successes of `run(s)` -> (episode, success) over s = seed, seed + 1, ..."""
    demos, s, out_of_steps = [], seed, 0
    while len(demos) < n_episodes:
        if s - seed >= attempts_for(n_episodes):
            raise DemonstrationError(
                f"demonstrations: the {task} expert succeeded on {len(demos)} of {s - seed} episodes "
                f"({out_of_steps} ran out of steps; a longer --max-steps may help), expected {n_episodes}")
        episode, success = run(s)
        if success:
            demos.append(episode)
        out_of_steps += episode.out_of_steps
        s += 1
    return demos


def collect_demos(task: str, n_episodes: int, seed: int = 0) -> list[Episode]:
    """`n_episodes` successful expert episodes, trying episode seeds seed, seed + 1, ..."""
    if task not in TASKS:
        raise ValueError(f"task: expected one of {TASKS}, got {task!r}")
    if isinstance(n_episodes, bool) or not isinstance(n_episodes, int) or n_episodes < 1:
        raise ValueError(f"n_episodes: expected an int >= 1, got {n_episodes!r}")
    return successful_episodes(lambda s: run_expert(task, s), n_episodes, seed, task)


def expert_outcomes(run, n_episodes: int, seed: int) -> tuple[float, int]:
    """An expert's success rate on episode seeds seed .. seed + n_episodes - 1 of `run(s)` ->
    (episode, success), and how many of them ran out of steps."""
    episodes = [run(seed + i) for i in range(n_episodes)]
    return float(np.mean([ok for _, ok in episodes])), sum(ep.out_of_steps for ep, _ in episodes)


def expert_success_rate(task: str, n_episodes: int, seed: int = 0) -> float:
    """The scripted expert's success rate on episode seeds seed .. seed + n_episodes - 1."""
    return expert_outcomes(lambda s: run_expert(task, s), n_episodes, seed)[0]


# ---------------------------------------------------------------------------------------
# The suite, as train_toy.py drives it
# ---------------------------------------------------------------------------------------


class ToySuite:
    """What `train_toy.main` needs of a benchmark, for the toy's tasks (a module-level class, so a
    worker process can unpickle it; `benchmarks/pointmaze.py` defines the same for a maze).

    `origin` is where the agent's position sits in the observation: the toy's actions are target
    positions, predicted relative to it (`data.build_dataset`); None means actions as they are.
    """

    name = "toy"
    tasks = TASKS
    obs_dim, act_dim, origin = OBS_DIM, ACT_DIM, AGENT_XY
    supports_studies = True

    def key(self) -> dict:
        """What, beyond the config, determines a checkpoint trained on this suite (nothing here)."""
        return {}

    make = staticmethod(make)
    collect_demos = staticmethod(collect_demos)
    expert_success_rate = staticmethod(expert_success_rate)

    @staticmethod
    def expert_outcomes(task: str, n_episodes: int, seed: int) -> tuple[float, int]:
        """(success rate, episodes out of steps) of the task's expert on the given episode seeds."""
        return expert_outcomes(lambda s: run_expert(task, s), n_episodes, seed)

    # what the rendered frames' colours show (toy_env.ToyEnv.render), for the tasks' figure
    colours = {"agent": (60, 90, 200), "goal": (150, 220, 150), "block": (220, 140, 60),
               "obstacle, junction, cue": (90, 90, 90), "parking spot": (150, 180, 240),
               "the fork's other goal": (240, 190, 190)}

    def marks(self, task: str, seed: int) -> dict[str, tuple[float, float]]:
        """Points of episode `seed` worth an arrow in the tasks' figure, in its pixels: the fork's cue
        (the junction's marker shifted 3 cm toward the goal's side)."""
        if task != "fork":
            return {}
        env = make(task, render_mode="rgb_array")
        env.reset(seed=seed)
        cue = env.state()["aux"] + np.array([env.side * CUE_SHIFT, 0.0])
        px = env.render().shape[0] / SIZE
        return {"cue": (cue[0] * px, env.render().shape[0] - cue[1] * px)}

    def expert_path(self, task: str, seed: int) -> tuple[np.ndarray, np.ndarray]:
        """The first frame of episode `seed` and the expert's path on it, in the frame's pixels."""
        env = make(task, render_mode="rgb_array")
        env.reset(seed=seed)
        frame = env.render()
        episode, _ = run_expert(task, seed)
        xy = (episode.observations[:, AGENT_XY] + 1) / 2 * frame.shape[0]  # (T, 2), y up
        return frame, np.stack([xy[:, 0], frame.shape[0] - xy[:, 1]], axis=1)


TOY = ToySuite()
