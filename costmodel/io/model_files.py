"""The files of a model directory (docs/model.md "Artifact"), torch-free so that the store and
the service name them without importing the network code."""

WEIGHTS_FILE = "model.safetensors"   # the weights (safetensors: data, never code)
CARD_FILE = "card.json"              # the model card
