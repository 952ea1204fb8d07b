"""The learning pipeline: the neural ODE (the one place the network is evaluated), datasets from bags, training, model artifacts, open-loop evaluation and data collection."""

__all__: list[str] = []  # a namespace: import from the modules
