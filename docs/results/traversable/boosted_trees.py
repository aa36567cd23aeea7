"""Gradient-boosted regression trees for a 0/1 label (logistic loss, Newton leaves on histogram
bins), small enough to read: the measurement's nonlinear stack (round 11, ``pioneer_tries.py``).
The project has no tree library as a dependency (pyproject: numpy, scipy, torch …), and this is a
post-hoc measurement, not a model a card holds.

Fixed before any run (not tuned): 32 quantile bins per input, trees of depth 3, 100 rounds,
learning rate 0.1, L2 on the leaves 1.0, at least 100 poses on each side of a split."""

from __future__ import annotations

import numpy as np

BINS, DEPTH, ROUNDS, RATE, L2, MIN_LEAF = 32, 3, 100, 0.1, 1.0, 100


class BoostedTrees:
    """``P = σ(F(x))``, ``F`` a sum of depth-:data:`DEPTH` trees fitted to the logistic loss's
    gradient and curvature on the training inputs ``x`` ``[N, D]`` and labels ``y``."""

    def __init__(self, x: np.ndarray, y: np.ndarray) -> None:
        quantiles = np.linspace(0, 1, BINS + 1)[1:-1]
        self.edges = [np.unique(np.quantile(column, quantiles)) for column in x.T]
        binned = self._binned(x)
        self.base = float(np.log(max(y.mean(), 1e-6) / max(1 - y.mean(), 1e-6)))
        score = np.full(y.size, self.base)
        self.trees: list[list[tuple[int, int, float]]] = []   # per tree, per node: (input, bin ≤, leaf value)
        for _ in range(ROUNDS):
            p = 1.0 / (1.0 + np.exp(-score))
            tree, update = self._tree(binned, p - y, p * (1 - p))
            self.trees.append(tree)
            score += update

    def _binned(self, x: np.ndarray) -> np.ndarray:
        return np.column_stack([np.searchsorted(edges, column, side="right") for edges, column in zip(self.edges, x.T)])

    def _tree(self, binned: np.ndarray, g: np.ndarray, h: np.ndarray) -> tuple[list[tuple[int, int, float]], np.ndarray]:
        """One tree, heap-ordered (node n's children 2n + 1, 2n + 2; a leaf's input −1), and its
        update of the training score."""
        nodes: list[tuple[int, int, float]] = [(-1, 0, 0.0)] * (2 ** (DEPTH + 1) - 1)
        update = np.zeros(g.size)
        stack = [(0, np.arange(g.size), 0)]
        while stack:
            node, rows, depth = stack.pop()
            G, H = g[rows].sum(), h[rows].sum()
            split = self._split(binned[rows], g[rows], h[rows], G, H) if depth < DEPTH else None
            if split is None:
                value = -RATE * G / (H + L2)
                nodes[node] = (-1, 0, value)
                update[rows] = value
                continue
            feature, threshold = split
            nodes[node] = (feature, threshold, 0.0)
            left = binned[rows, feature] <= threshold
            stack += [(2 * node + 1, rows[left], depth + 1), (2 * node + 2, rows[~left], depth + 1)]
        return nodes, update

    def _split(self, binned: np.ndarray, g: np.ndarray, h: np.ndarray, G: float, H: float) -> tuple[int, int] | None:
        best, found = 0.0, None
        parent = G * G / (H + L2)
        for feature in range(binned.shape[1]):
            column = binned[:, feature]
            count = np.cumsum(np.bincount(column, minlength=BINS))[:-1]
            gl = np.cumsum(np.bincount(column, weights=g, minlength=BINS))[:-1]
            hl = np.cumsum(np.bincount(column, weights=h, minlength=BINS))[:-1]
            gain = gl ** 2 / (hl + L2) + (G - gl) ** 2 / (H - hl + L2) - parent
            gain[(count < MIN_LEAF) | (g.size - count < MIN_LEAF)] = -np.inf
            k = int(np.argmax(gain))
            if gain[k] > best:
                best, found = float(gain[k]), (feature, k)
        return found

    def predict(self, x: np.ndarray) -> np.ndarray:
        """P of new inputs ``x`` ``[N, D]``."""
        binned = self._binned(x)
        score = np.full(x.shape[0], self.base)
        every = np.arange(x.shape[0])
        for tree in self.trees:
            features, thresholds, values = (np.array([node[k] for node in tree]) for k in range(3))
            node = np.zeros(x.shape[0], dtype=np.int64)
            for _ in range(DEPTH):
                feature = features[node]
                left = binned[every, np.maximum(feature, 0)] <= thresholds[node]
                node = np.where(feature >= 0, np.where(left, 2 * node + 1, 2 * node + 2), node)
            score += values[node]
        return 1.0 / (1.0 + np.exp(-score))
