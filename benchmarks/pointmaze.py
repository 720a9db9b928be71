"""The toy's comparison on gymnasium-robotics' PointMaze (MuJoCo): an environment nobody here wrote.

Reading order: after `train_toy.py`, whose run this drives on a maze instead of the toy's tasks
(one task per run: the maze). Needs the optional extra, `pip install -r requirements-maze.txt`.

- `MazeEnv`: PointMaze with the goal-conditioned dict flattened to (x, y, vx, vy, goal x, goal y),
  its own force action in [-1, 1]^2, the episode ending on success (`continuing_task=False`) and
  a top-down picture drawn here from the maze's cells (MuJoCo's renderer needs OpenGL).
- `WaypointExpert`: the scripted expert in the style of D4RL's maze2d data generation, written
  here from its description: a shortest route on the cell grid (breadth-first search from the
  goal's cell), waypoints at cell centres, a PD law toward the next one on the force action,
  Gaussian action noise.
- `MazeSuite`: what `train_toy.main` needs of a benchmark (see `experts.ToySuite`).

The policies predict the env's forces as they are (no origin: a force is not relative to the
agent's position), 5 executed per chunk, on the same episode seeds, as on the toy:

    python benchmarks/pointmaze.py --env PointMaze_UMaze-v3      # five policies + dynamic inference
    python benchmarks/pointmaze.py --env PointMaze_Large-v3 --expert-only --episodes 100
    python benchmarks/pointmaze.py --maze-map my_maze.json --quick
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import io
import json
import sys
from collections import deque
from pathlib import Path

import gymnasium as gym
import numpy as np

with contextlib.redirect_stderr(io.StringIO()):  # its import prints a notice about its Adroit envs, not ours
    import gymnasium_robotics

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import experts  # noqa: E402
import toy_env  # noqa: E402

gym.register_envs(gymnasium_robotics)

MAZES = ("PointMaze_UMaze-v3", "PointMaze_Medium-v3", "PointMaze_Large-v3")
OBS_DIM, ACT_DIM = 6, 2
KP, KD, NOISE = 10.0, 1.0, 0.1  # D4RL's waypoint controller: force = KP (waypoint - x) - KD v, + noise
PX = 24  # pixels per maze cell in the pictures drawn here


FREE = (0, "g", "r", "c")  # gymnasium-robotics' free cells: plain, goal, reset, and either (the Diverse mazes)
STEPS_PER_CELL, MIN_STEPS = 50, 300  # a custom layout's default step limit (see `default_max_steps`)
MAX_CELLS = 40 * 40  # larger layouts take MuJoCo minutes to build and the expert hours to run


def _is_free(cell) -> bool:
    return cell in FREE and not isinstance(cell, bool)


def check_maze_map(maze_map) -> list[list]:
    """A layout as gymnasium-robotics takes it: rows of 1 (wall) and free cells (0, or 'g', 'r',
    'c' for goal, reset and either), closed by walls, every free cell reachable."""
    if (not isinstance(maze_map, list) or len(maze_map) < 3
            or any(not isinstance(row, list) or len(row) != len(maze_map[0]) for row in maze_map)
            or len(maze_map[0]) < 3):
        raise ValueError("maze_map: expected a list of at least 3 rows of equal length >= 3")
    if len(maze_map) * len(maze_map[0]) > MAX_CELLS:
        raise ValueError(f"maze_map: expected at most {MAX_CELLS} cells, got {len(maze_map)} x {len(maze_map[0])}")
    if any(not (_is_free(cell) or (cell == 1 and not isinstance(cell, bool))) for row in maze_map for cell in row):
        raise ValueError("maze_map: expected cells of 1 (wall), 0 (free), or 'g', 'r', 'c' (free goal/reset cells)")
    border = maze_map[0] + maze_map[-1] + [row[0] for row in maze_map] + [row[-1] for row in maze_map]
    if any(cell != 1 for cell in border):
        raise ValueError("maze_map: expected walls (1) all around the border")
    free = [(r, c) for r, row in enumerate(maze_map) for c, cell in enumerate(row) if _is_free(cell)]
    if len(free) < 2:
        raise ValueError("maze_map: expected at least 2 free cells (a start and a goal)")
    if len(_distances(maze_map, free[0])) != len(free):
        raise ValueError("maze_map: expected every free cell to be reachable from every other")
    # gymnasium-robotics draws goals from 'g' and 'c' cells and resets from 'r' and 'c' cells; only a
    # map with none of the three draws both from its plain 0 cells
    marked = {maze_map[r][c] for r, c in free} - {0}
    for role, marks in (("goal", {"g", "c"}), ("reset", {"r", "c"})):
        if marked and not marked & marks:
            raise ValueError(f"maze_map: a map with {sorted(marked)} cells needs a {role} cell too "
                             f"({' or '.join(sorted(marks))}); plain 0 cells count only in a map of no marked cells")
    return maze_map


def _distances(maze_map, start: tuple[int, int]) -> dict[tuple[int, int], int]:
    """Breadth-first search over the free cells: steps from `start` to every reachable cell."""
    dist, queue = {start: 0}, deque([start])
    while queue:
        r, c = queue.popleft()
        for nr, nc in ((r - 1, c), (r + 1, c), (r, c - 1), (r, c + 1)):
            if _is_free(maze_map[nr][nc]) and (nr, nc) not in dist:
                dist[nr, nc] = dist[r, c] + 1
                queue.append((nr, nc))
    return dist


def default_max_steps(maze_map) -> int:
    """A custom layout's step limit: 50 steps per cell of its longest shortest route (the expert
    averages about 21 steps a cell and needs at most 30 on the registered mazes), at least UMaze's
    300. UMaze gives 300 (its registered limit), Medium 550 (600), Large 950 (800)."""
    free = [(r, c) for r, row in enumerate(maze_map) for c, cell in enumerate(row) if _is_free(cell)]
    longest = max(max(_distances(maze_map, cell).values()) for cell in free)
    return max(MIN_STEPS, STEPS_PER_CELL * longest)


class MazeEnv:
    """One PointMaze episode at a time, through gymnasium's API, as `rollout.evaluate` steps it."""

    def __init__(self, env_id: str, maze_map: list | None = None, max_steps: int | None = None,
                 render_mode: str | None = None):
        kwargs = {"continuing_task": False}
        if maze_map is not None:
            kwargs["maze_map"] = maze_map
        if max_steps is not None:
            kwargs["max_episode_steps"] = max_steps
        self.env = gym.make(env_id, **kwargs)
        self.maze = self.env.unwrapped.maze
        self.render_mode = render_mode
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (OBS_DIM,), np.float32)
        self.action_space = self.env.action_space
        self.last = None

    def _flat(self, obs: dict) -> np.ndarray:
        self.last = obs
        return np.concatenate([obs["observation"], obs["desired_goal"]]).astype(np.float32)

    def reset(self, *, seed: int | None = None):
        obs, info = self.env.reset(seed=seed)
        return self._flat(obs), info

    def step(self, action):
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (ACT_DIM,) or not np.isfinite(a).all():
            raise ValueError(f"action: expected {ACT_DIM} finite values, got {a}")
        obs, reward, terminated, truncated, info = self.env.step(np.clip(a, -1.0, 1.0).astype(np.float32))
        info = {**info, "is_success": bool(info["success"])}
        return self._flat(obs), float(reward), bool(terminated), bool(truncated), info

    def cell(self, xy: np.ndarray) -> tuple[int, int]:
        r, c = self.maze.cell_xy_to_rowcol(np.asarray(xy))
        return int(r), int(c)

    def render(self) -> np.ndarray | None:
        """A top-down picture: walls dark, the goal's success disc green, the agent blue."""
        if self.render_mode != "rgb_array":
            return None
        if self.last is None:
            raise gym.error.ResetNeeded("render() called before reset(): there is no scene to draw yet")
        walls, px = np.array([[cell == 1 for cell in row] for row in self.maze.maze_map], dtype=float), PX
        img = np.where(np.kron(walls, np.ones((px, px)))[..., None] == 1, 90, 245).repeat(3, -1).astype(np.uint8)
        yy, xx = np.mgrid[0:img.shape[0], 0:img.shape[1]]

        def disc(xy, radius, color):
            r, c = self._pixel(xy, px)
            img[(yy - r) ** 2 + (xx - c) ** 2 <= (radius * px) ** 2] = color

        disc(self.last["desired_goal"], 0.45, (150, 220, 150))
        disc(self.last["achieved_goal"], 0.15, (60, 90, 200))
        return img

    def _pixel(self, xy, px: int) -> tuple[float, float]:
        """(row, col) in pixels of a position in metres (cell centres at the middle of their square)."""
        m = self.maze
        col = (xy[0] + m.x_map_center) / m.maze_size_scaling
        row = (m.y_map_center - xy[1]) / m.maze_size_scaling
        return row * px, col * px


class WaypointExpert:
    """D4RL maze2d-style: next cell centre on a shortest route, PD force toward it, Gaussian noise."""

    def __init__(self, rng: np.random.Generator, noise: float = NOISE):
        self.rng, self.noise = rng, noise
        self.goal_cell, self.dist = None, {}

    def route_to(self, env: MazeEnv) -> None:
        """Breadth-first distances to the goal's cell, recomputed only when the goal moves."""
        goal_cell = env.cell(env.last["desired_goal"])
        if goal_cell != self.goal_cell:
            self.goal_cell, self.dist = goal_cell, _distances(env.maze.maze_map, goal_cell)

    def waypoint(self, env: MazeEnv, xy: np.ndarray) -> np.ndarray:
        self.route_to(env)
        cell = env.cell(xy)
        if cell == self.goal_cell:
            return env.last["desired_goal"]
        r, c = cell
        nxt = min(((r - 1, c), (r + 1, c), (r, c - 1), (r, c + 1)), key=lambda n: self.dist.get(n, np.inf))
        return env.maze.cell_rowcol_to_xy(np.array(nxt))  # the next cell's centre on the route

    def act(self, env: MazeEnv) -> np.ndarray:
        obs = env.last["observation"]
        xy, v = obs[:2], obs[2:]
        force = KP * (self.waypoint(env, xy) - xy) - KD * v + self.rng.normal(0.0, self.noise, 2)
        return np.clip(force, -1.0, 1.0).astype(np.float32)


class MazeSuite:
    """One maze as a benchmark of one task (see `experts.ToySuite` for what each member means)."""

    obs_dim, act_dim, origin = OBS_DIM, ACT_DIM, None
    supports_studies = False
    colours = {"wall": (90, 90, 90), "goal (success disc)": (150, 220, 150), "agent": (60, 90, 200)}
    code_files = ("benchmarks/pointmaze.py",)  # beside provenance.CODE_FILES, what determines a maze run's numbers

    def __init__(self, env_id: str = MAZES[0], maze_map: list | None = None, max_steps: int | None = None):
        if env_id not in gym.registry or not env_id.startswith("PointMaze_"):
            raise ValueError(f"env: expected a registered PointMaze id (e.g. {', '.join(MAZES)}), got {env_id!r}")
        if max_steps is not None and (isinstance(max_steps, bool) or not isinstance(max_steps, int) or max_steps < 1):
            raise ValueError(f"max_steps: expected an int >= 1, got {max_steps!r}")
        self.maze_map = None if maze_map is None else check_maze_map(maze_map)
        if max_steps is None and maze_map is not None:
            max_steps = default_max_steps(self.maze_map)  # not the id's limit, which is meant for its own layout
        self.env_id, self.max_steps = env_id, max_steps
        short = env_id.removeprefix("PointMaze_").rsplit("-v", 1)[0]
        layout = hashlib.sha1(json.dumps(self.maze_map).encode()).hexdigest()[:8] if maze_map is not None else ""
        self.name = short if maze_map is None else f"{short}-custom-{layout}"  # the layout's identity
        self.tasks = (self.name,)

    def key(self) -> dict:
        """The maze's identity: its id, layout, step limit (None: the id's) and the expert's noise."""
        return {"env": self.env_id, "maze_map": self.maze_map, "max_steps": self.max_steps, "expert_noise": NOISE}

    def make(self, task: str, render_mode: str | None = None) -> MazeEnv:
        if task != self.name:
            raise ValueError(f"task: expected {self.name!r}, got {task!r}")
        return MazeEnv(self.env_id, self.maze_map, self.max_steps, render_mode)

    def run_expert(self, seed: int, env: MazeEnv | None = None) -> tuple[toy_env.Episode, bool]:
        env = env or self.make(self.name)
        return experts.roll_out_expert(env, WaypointExpert(np.random.default_rng([seed, 7])), seed)

    def collect_demos(self, task: str, n_episodes: int, seed: int = 0) -> list[toy_env.Episode]:
        env = self.make(task)
        return experts.successful_episodes(lambda s: self.run_expert(s, env), n_episodes, seed, task)

    def expert_outcomes(self, task: str, n_episodes: int, seed: int = 0) -> tuple[float, int]:
        env = self.make(task)
        return experts.expert_outcomes(lambda s: self.run_expert(s, env), n_episodes, seed)

    def expert_success_rate(self, task: str, n_episodes: int, seed: int = 0) -> float:
        return self.expert_outcomes(task, n_episodes, seed)[0]

    def expert_path(self, task: str, seed: int) -> tuple[np.ndarray, np.ndarray]:
        env = self.make(task, render_mode="rgb_array")
        episode, _ = self.run_expert(seed, env)
        env.reset(seed=seed)
        frame = env.render()
        rows_cols = np.array([env._pixel(xy, PX) for xy in episode.observations[:, :2]])
        return frame, rows_cols[:, ::-1]


def main(argv: list[str] | None = None) -> dict | float:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], add_help=False)
    parser.add_argument("--env", default=MAZES[0], help=f"a registered PointMaze id (default {MAZES[0]})")
    parser.add_argument("--maze-map", default=None, help="a JSON file: a list of rows of 1 (wall) and 0 (free)")
    parser.add_argument("--max-steps", type=int, default=None,
                        help="episode step limit (default: the id's; a custom layout's from its size)")
    parser.add_argument("--expert-only", action="store_true", help="run only the expert; print its success rate")
    parser.add_argument("--episodes", type=int, default=None, help="episodes of --expert-only (default 100)")
    parser.add_argument("--eval-seed", type=int, default=100_000, help="first episode seed of --expert-only")
    parser.add_argument("-h", "--help", action="store_true")
    args, rest = parser.parse_known_args(argv)
    if args.help:
        parser.print_help()
        print("\nEvery other flag is train_toy.py's (python train_toy.py --help); --study is the toy's only.")
        return {}
    try:
        maze_map = None
        if args.maze_map is not None:
            try:
                maze_map = json.loads(Path(args.maze_map).read_text())
            except (OSError, json.JSONDecodeError) as e:
                raise ValueError(f"maze_map: cannot read {args.maze_map} as JSON ({e})") from None
        suite = MazeSuite(args.env, maze_map, args.max_steps)
        if args.expert_only and rest:
            raise ValueError(f"--expert-only: runs the expert alone and takes no training flags, got {' '.join(rest)}")
        if not args.expert_only and args.episodes is not None:
            raise ValueError("--episodes: counts --expert-only's episodes; a training run takes --episodes-per-task")
        episodes = 100 if args.episodes is None else args.episodes
        if episodes < 1 or args.eval_seed < 0:
            raise ValueError(f"--episodes, --eval-seed: expected >= 1 and >= 0, got {episodes} and {args.eval_seed}")
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        raise SystemExit(2) from None
    if args.expert_only:
        rate, out_of_steps = suite.expert_outcomes(suite.name, episodes, seed=args.eval_seed)
        print(f"expert_success={rate:.2f} out_of_steps={out_of_steps}")
        return rate
    import train_toy

    rest = [*rest, "--eval-seed", str(args.eval_seed)]
    if not any(a == "--out" or a.startswith("--out=") for a in rest):
        rest += ["--out", f"runs/pointmaze-{suite.name}"]
    return train_toy.main(rest, suite)


def main_cli(argv: list[str] | None = None):
    """`main`, with an expert that cannot give the demonstrations reported in one line (exit 1)."""
    try:
        return main(argv)
    except experts.DemonstrationError as e:
        print(f"error: {e}", file=sys.stderr)
        raise SystemExit(1) from None


if __name__ == "__main__":
    main_cli()
