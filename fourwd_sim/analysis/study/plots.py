"""
``DIR/report.md``: the study in plots a person reads at a glance.

A grid: a map of each measure over each pair of varied parameters (the others at their
middle value), one panel per condition, and lines over each parameter. A Sobol sample: the
indices as bars, per condition.
"""
from __future__ import annotations

import itertools
import math
from pathlib import Path
from typing import Any

import numpy as np

from .spec import Study

SKIP = ('car', 'speed', 'surface', 'max_steering_uncertain')


def _numeric(data: dict, study: Study) -> list[str]:
    return [c for c in data if c not in SKIP and c not in study.keys
            and all(v is None or isinstance(v, float) for v in data[c])]


def _slug(text: str) -> str:
    return ''.join(ch if ch.isalnum() else '_' for ch in text)


def _grid_figures(study: Study, data: dict, out: Path) -> list[str]:
    import matplotlib.pyplot as plt

    lines = []
    axes_vals = [sorted({float(v) for v in study.values[:, j]})
                 for j in range(len(study.keys))]
    middle = [vals[len(vals) // 2] for vals in axes_vals]
    conds = [(s, v) for s in study.surfaces for v in study.speeds]
    index = {}
    for i in range(len(data['car'])):
        key = (data['surface'][i], data['speed'][i],
               tuple(float(data[k][i]) for k in study.keys))
        index[key] = i

    def value(m: str, s: str, v: float, point: tuple) -> float:
        i = index.get((s, v, point))
        x = None if i is None else data[m][i]
        return math.nan if x is None else x

    for m in _numeric(data, study):
        lines.append(f'### {m}\n')
        for a, b in itertools.combinations(range(len(study.keys)), 2):
            fig, axs = plt.subplots(len(study.surfaces), len(study.speeds), squeeze=False,
                                    figsize=(3.2 * len(study.speeds),
                                             2.8 * len(study.surfaces)))
            for (s, v), ax in zip(conds, axs.ravel()):
                z = np.full((len(axes_vals[b]), len(axes_vals[a])), math.nan)
                for ia, xa in enumerate(axes_vals[a]):
                    for ib, xb in enumerate(axes_vals[b]):
                        point = list(middle)
                        point[a], point[b] = xa, xb
                        z[ib, ia] = value(m, s, v, tuple(point))
                mesh = ax.pcolormesh(axes_vals[a], axes_vals[b], z, shading='nearest')
                fig.colorbar(mesh, ax=ax)
                ax.set_title(f'{s}, {v:g} m/s', fontsize=9)
                ax.set_xlabel(study.keys[a], fontsize=8)
                ax.set_ylabel(study.keys[b], fontsize=8)
            fig.suptitle(m)
            fig.tight_layout()
            name = f'map_{_slug(m)}_{a}_{b}.png'
            fig.savefig(out / name, dpi=70)
            plt.close(fig)
            lines.append(f'![{m} over {study.keys[a]} and {study.keys[b]}]({name})\n')
        fig, axs = plt.subplots(1, len(study.keys), squeeze=False,
                                figsize=(4 * len(study.keys), 3))
        for j, ax in enumerate(axs.ravel()):
            for s, v in conds:
                ys = []
                for x in axes_vals[j]:
                    point = list(middle)
                    point[j] = x
                    ys.append(value(m, s, v, tuple(point)))
                ax.plot(axes_vals[j], ys, 'o-', label=f'{s}, {v:g} m/s')
            ax.set_xlabel(study.keys[j])
            ax.grid(True)
        axs.ravel()[0].set_ylabel(m)
        axs.ravel()[-1].legend(fontsize=7)
        fig.tight_layout()
        name = f'lines_{_slug(m)}.png'
        fig.savefig(out / name, dpi=70)
        plt.close(fig)
        lines.append(f'![{m} over each parameter]({name})\n')
    return lines


def _sobol_figures(study: Study, indices: dict, out: Path) -> list[str]:
    import matplotlib.pyplot as plt

    per = indices if any(k.startswith('speed=') for k in indices) else {'': indices}
    lines = []
    for cond, measures in per.items():
        if not measures:
            continue
        n = len(measures)
        fig, axs = plt.subplots(1, n, squeeze=False, figsize=(max(3.0 * n, 4), 3))
        x = np.arange(len(study.keys))
        for ax, (m, by_key) in zip(axs.ravel(), measures.items()):
            s1 = [by_key[k]['S1'] for k in study.keys]
            st = [by_key[k]['ST'] for k in study.keys]
            e1 = [by_key[k]['S1_ci95'] for k in study.keys]
            et = [by_key[k]['ST_ci95'] for k in study.keys]
            ax.bar(x - 0.2, s1, 0.4, yerr=e1, label='S1')
            ax.bar(x + 0.2, st, 0.4, yerr=et, label='ST')
            ax.set_xticks(x, study.keys, rotation=30, ha='right', fontsize=7)
            ax.set_title(m, fontsize=8)
        axs.ravel()[0].legend()
        fig.suptitle(cond or 'Sobol indices')
        fig.tight_layout()
        name = f'sobol_{_slug(cond) or "all"}.png'
        fig.savefig(out / name, dpi=70)
        plt.close(fig)
        lines.append(f'![Sobol indices {cond}]({name})\n')
    return lines


def write_report(study: Study, table: Any, indices: dict | None, out: Path) -> Path:
    """Write report.md and its PNGs; return the report's path."""
    import matplotlib
    matplotlib.use('Agg')

    data = table.to_pydict()
    text = [f'# Study: {study.path.name}\n',
            f'{study.n_cars} cars x {len(study.surfaces)} surfaces x {len(study.speeds)} '
            f"speeds; varied: {', '.join(study.keys)}; measures: {', '.join(study.measures)}."
            '\n', 'Results: `results.parquet`, `results.csv` (one row per car and condition).\n']
    if study.sobol is None:
        text.append('## Maps and lines (the other parameters at their middle value)\n')
        text += _grid_figures(study, data, out)
    elif indices is not None:
        text.append(f"## Sobol indices (SALib, N = {study.sobol['n']}, first order and "
                    'total, 95 % intervals)\n')
        text += _sobol_figures(study, indices, out)
    path = out / 'report.md'
    path.write_text('\n'.join(text))
    return path
