"""The training digest covers the code of every architecture a training can build."""

from costmodel.learn.provenance import PACKAGE, TRAINING_SOURCES


def test_training_sources_exist_and_cover_the_heading_aware_training():
    assert all((PACKAGE / name).is_file() for name in TRAINING_SOURCES)
    # a heading-aware training's numbers depend on these: a cached one is stale when they change
    assert {"model/fourier.py", "model/heading_model.py", "learn/crops.py", "learn/architectures.py"} <= set(
        TRAINING_SOURCES)


def test_training_sources_cover_the_traversability_classifier():
    # a classifier's numbers depend on its loss, its calibration and the label it learns
    assert {"learn/classify.py", "learn/pooled_calibration.py", "core/traversability.py"} <= set(TRAINING_SOURCES)
