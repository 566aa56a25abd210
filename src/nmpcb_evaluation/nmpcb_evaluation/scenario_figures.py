"""Draw the scenario families, a few seeds of each, to one PNG (matplotlib, Agg).

    python -m nmpcb_evaluation.scenario_figures [--out docs/scenario_families.png] [--seeds 3]

Seeds are the benchmarks' (from EVALUATION_SEED_BASE): obstacles in grey, walkers in orange
where they start with their course over the first WALKER_COURSE_S of the run dotted, the start
pose as an arrow in blue, the goal in green, the world's bounds as the frame.
"""
from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from nmpcb_common.geometry import Circle  # noqa: E402
from nmpcb_planner.dataset import EVALUATION_SEED_BASE  # noqa: E402
from nmpcb_sim.generators import FAMILIES  # noqa: E402

# The walkers' course drawn: the time a car at its nominal speed takes to cross the square [s].
WALKER_COURSE_S = 25.0


def _patch(obstacle, colour: str):
    patch = (plt.Circle(obstacle.center, obstacle.radius) if isinstance(obstacle, Circle)
             else plt.Polygon(obstacle.vertices, closed=True))
    patch.set(facecolor=colour, edgecolor='0.2', linewidth=0.5)
    return patch


def draw(out: Path, seeds: int = 3) -> Path:
    """Write the figure: a row per family, a column per seed."""
    fig, axes = plt.subplots(len(FAMILIES), seeds, figsize=(3.2 * seeds, 2.6 * len(FAMILIES)), squeeze=False)
    for row, (name, generate) in enumerate(FAMILIES.items()):
        for col in range(seeds):
            ax = axes[row, col]
            scenario = generate(EVALUATION_SEED_BASE + col)
            for o in scenario.obstacles:
                ax.add_patch(_patch(o, '0.6'))
            for walker in scenario.moving_obstacles:
                ax.add_patch(_patch(walker.shape, 'tab:orange'))
                course = [walker.reference + walker.offset(t) for t in np.linspace(0.0, WALKER_COURSE_S, 100)]
                ax.plot(*np.array(course).T, color='tab:orange', linestyle=':', linewidth=1.0)
            x, y, theta = scenario.start
            ax.annotate('', xy=(x + 3 * np.cos(theta), y + 3 * np.sin(theta)), xytext=(x, y),
                        arrowprops={'arrowstyle': '->', 'color': 'tab:blue', 'linewidth': 1.5})
            ax.plot(*scenario.goal[:2], marker='*', color='tab:green', markersize=10)
            x0, y0, x1, y1 = scenario.bounds
            ax.set_xlim(x0, x1)
            ax.set_ylim(y0, y1)
            ax.set_aspect('equal')
            ax.tick_params(labelsize=6)
            ax.set_title(f'{name}, seed {col}', fontsize=8)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--out', type=Path, default=Path('docs/scenario_families.png'))
    parser.add_argument('--seeds', type=int, default=3)
    args = parser.parse_args(argv)
    print(draw(args.out, args.seeds))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
