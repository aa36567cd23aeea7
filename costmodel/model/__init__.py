"""What a cost model sees and computes: corner features, windows and heading-aware windows, the
CNN, exact dense scoring, the safetensors artifact and its card, `CostModel`, ensembles, the
training input range, the built-in geometric model, and the one scoring call of any model
(``costmaps.score`` → ``ScoredCostmap``).

Torch starts here (this package's own `__init__` imports nothing).
"""
