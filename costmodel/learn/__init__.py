"""How models are made: the one recipe (torch-free), augmentation, training and evaluation,
transfer between robots, and where independent trainings run (processes or a Ray cluster).
"""
