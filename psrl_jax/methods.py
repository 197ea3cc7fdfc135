"""Methods of the paper as switches over one network and one loss (DESIGN section 1).

| method          | policy input                 | losses                           |
| --------------- | ---------------------------- | -------------------------------- |
| psrl            | [g(o), h(o)]                 | RL + beta * MSE(g(o), s)         |
| e2e-bottleneck  | [g(o), h(o)], same as psrl   | RL only (beta forced to 0)       |
| e2e             | CNN(o) features, no bottleneck | RL only                        |
| true-state      | s (no pixels)                | RL only                          |
"""

from __future__ import annotations

from typing import NamedTuple


class Method(NamedTuple):
    name: str
    pixels: bool  # the agent sees frame stacks (else the true state)
    bottleneck: bool  # heads read [g, h] (else the encoder's features, or s)
    supervised: bool  # beta * supervised loss on g (else beta is forced to 0)


METHODS = {
    "psrl": Method("psrl", pixels=True, bottleneck=True, supervised=True),
    "e2e-bottleneck": Method("e2e-bottleneck", pixels=True, bottleneck=True, supervised=False),
    "e2e": Method("e2e", pixels=True, bottleneck=False, supervised=False),
    "true-state": Method("true-state", pixels=False, bottleneck=False, supervised=False),
}
