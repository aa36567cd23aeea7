"""What decides a trained model's numbers, as a digest: the source of the training code. A cached
training (the experiments' cache, a Ray cluster's check that it trains with this code) is
reused only under the same digest."""

from __future__ import annotations

import ast
import hashlib
from collections.abc import Sequence
from functools import lru_cache
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1]   # costmodel/
# The code a trained model depends on (saving and loading are checked by loading: an
# incompatible artifact change fails loudly rather than silently reusing stale results). The
# automatic choice of a transfer (learn/transfer/selection.py) is computed from the trained
# models, not stored: changing it retrains nothing.
TRAINING_SOURCES = ("model/network.py", "model/features.py", "model/derived.py", "model/samples.py", "model/cost_model.py",
                    "model/ensemble.py", "model/members.py", "core/run.py", "core/robots.py",
                    "core/traversability.py",  # the traversable label a classifier learns
                    # the heading-aware network, its scoring and its crop training
                    "model/fourier.py", "model/heading_model.py",
                    # the residual model's linear part, its features and its fit
                    "model/linear_head.py", "model/heading_features.py", "model/heading_kernels.py",
                    "learn/residual.py",
                    *(f"learn/{name}.py" for name in ("recipe", "training", "fit", "metrics", "splits", "fallback",
                                                       "cards", "augment", "ensembles", "architectures", "crops",
                                                       "classify", "pooled_calibration", "targets")),
                    *(f"learn/transfer/{name}.py" for name in ("calibration", "split", "student_network",
                                                                  "variants")))


def _code_only(source: str) -> str:
    """The code of a module without comments and docstrings (its AST), so that editing
    documentation does not invalidate cached pools and models."""
    tree = ast.parse(source)
    for node in ast.walk(tree):
        body = getattr(node, "body", None)
        if (isinstance(body, list) and body and isinstance(body[0], ast.Expr)
                and isinstance(body[0].value, ast.Constant) and isinstance(body[0].value.value, str)):
            setattr(node, "body", body[1:] or [ast.Pass()])  # noqa: B010 - any node with a body (module, class, function): ast.AST has no `body`
    return ast.dump(tree)


def source_digest(paths: Sequence[Path]) -> str:
    """12 hex digits of sha256 over the code of Python source files (sorted by path)."""
    digest = hashlib.sha256()
    for path in sorted(paths):
        digest.update(path.relative_to(PACKAGE).as_posix().encode() + b"\0"
                      + _code_only(path.read_text(encoding="utf-8")).encode())
    return digest.hexdigest()[:12]


@lru_cache(maxsize=1)
def training_digest() -> str:
    """Digest of the code a training result depends on (:data:`TRAINING_SOURCES`)."""
    return source_digest([PACKAGE / name for name in TRAINING_SOURCES])
