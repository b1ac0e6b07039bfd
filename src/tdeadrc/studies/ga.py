"""The genetic algorithm the paper tuned its gains with: MATLAB ``ga``'s defaults
(stochastic-uniform selection, elitism, scattered crossover, Gaussian mutation that shrinks
over the generations, stall stop), seeded for reproducibility."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np


@dataclass
class GAOptions:
    """MATLAB ``ga`` defaults (R2020a) for a bound-constrained problem.

    ``population``: 50 for up to five variables, else 200; ``elite``: ⌈5 %⌉ of the
    population; ``crossover_fraction`` 0.8; ``max_generations`` 100 × variables; stop when
    the average relative change of the best value over ``stall_generations`` (50)
    generations is at most ``function_tolerance`` (1e-6).  Selection is stochastic
    uniform on rank-scaled fitness (1/√rank), crossover is scattered (a random binary
    mask), mutation is Gaussian with a standard deviation of ``mutation_scale`` × the
    range shrinking linearly to zero at ``max_generations`` (reflected at the bounds).
    """

    population: int | None = None
    elite: int | None = None
    crossover_fraction: float = 0.8
    max_generations: int | None = None
    stall_generations: int = 50
    function_tolerance: float = 1e-6
    mutation_scale: float = 0.1
    mutation_shrink: float = 1.0

    def resolved(self, nvars: int) -> "GAOptions":
        pop = self.population or (50 if nvars <= 5 else 200)
        return GAOptions(pop, self.elite if self.elite is not None else math.ceil(0.05 * pop),
                         self.crossover_fraction, self.max_generations or 100 * nvars,
                         self.stall_generations, self.function_tolerance, self.mutation_scale,
                         self.mutation_shrink)


def _stochastic_uniform(expectation: np.ndarray, n: int, rng: np.random.Generator
                        ) -> np.ndarray:
    wheel = np.cumsum(expectation) / expectation.sum()
    pos = (rng.random() + np.arange(n)) / n
    return np.minimum(np.searchsorted(wheel, pos, side="right"), expectation.size - 1)


def _reflect(x: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    x = np.where(x < lo, 2 * lo - x, x)
    x = np.where(x > hi, 2 * hi - x, x)
    return np.clip(x, lo, hi)


def genetic_algorithm(f: Callable[[np.ndarray], np.ndarray], lo: np.ndarray, hi: np.ndarray,
                      rng: np.random.Generator, options: GAOptions | None = None
                      ) -> tuple[np.ndarray, float, str, int]:
    """Minimise ``f`` (a whole population ``(S, P)`` → ``(S,)`` per call) within bounds.

    Returns ``(best x, best value, stop reason, generations)``.  See :class:`GAOptions`.
    """
    P = lo.shape[0]
    o = (options or GAOptions()).resolved(P)
    n, ne = o.population, min(o.elite, o.population)
    n_x = int(round(o.crossover_fraction * (n - ne)))
    n_m = n - ne - n_x
    span = hi - lo
    pop = lo + rng.random((n, P)) * span
    score = np.asarray(f(pop), dtype=float)
    best_hist = [float(score.min())]
    stop = "max generations"
    gen = 0
    for gen in range(1, o.max_generations + 1):
        order = np.argsort(score, kind="stable")
        rank = np.empty(n)
        rank[order] = np.arange(1, n + 1)
        n_par = 2 * n_x + n_m
        expectation = 1.0 / np.sqrt(rank)
        expectation *= n_par / expectation.sum()
        parents = _stochastic_uniform(expectation, n_par, rng)
        parents = parents[rng.permutation(n_par)]
        p1 = pop[parents[0:2 * n_x:2]]
        p2 = pop[parents[1:2 * n_x:2]]
        mask = rng.random((n_x, P)) < 0.5
        kids_x = np.where(mask, p1, p2)
        sigma = o.mutation_scale * max(0.0, 1.0 - o.mutation_shrink * gen / o.max_generations)
        pm = pop[parents[2 * n_x:]]
        kids_m = _reflect(pm + sigma * span * rng.standard_normal((n_m, P)), lo, hi)
        kids = np.concatenate([kids_x, kids_m])
        kid_score = np.asarray(f(kids), dtype=float) if kids.shape[0] else np.zeros(0)
        pop = np.concatenate([pop[order[:ne]], kids])
        score = np.concatenate([score[order[:ne]], kid_score])
        best_hist.append(float(score.min()))
        S = o.stall_generations
        if gen >= S:
            old, new = best_hist[-1 - S], best_hist[-1]
            if (old - new) / max(1.0, abs(new)) / S <= o.function_tolerance:
                stop = "stall"
                break
    i = int(np.argmin(score))
    return pop[i].copy(), float(score[i]), stop, gen
