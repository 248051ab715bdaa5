"""Orchestration: the demo, the experiments, episodes over the live graph, process launching and
figures. The top layer: it may import every package below it; nothing imports it."""
