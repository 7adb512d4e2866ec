"""Test-only reference plant: one servo joint θ̈ = −a·θ̇ + b·(u + d_v), discretised exactly (ZOH).

Independent of ``sim/plant.py`` on purpose: the controller tests check the laws against this closed
form, not against the project's own integrator.
"""

import math


class ZohServo:
    """Exact ZOH discretisation of θ̈ = -a·θ̇ + b·(u + d_v): constant u over each sample of h seconds."""

    def __init__(self, a, b, h, d_v=0.0):
        self.a, self.b, self.h, self.d_v = a, b, h, d_v
        self.theta = 0.0
        self.omega = 0.0

    def step(self, u_v):
        a, h = self.a, self.h
        acc = self.b * (u_v + self.d_v)
        if a == 0.0:
            self.theta += self.omega * h + 0.5 * acc * h * h
            self.omega += acc * h
            return
        phi = math.exp(-a * h)
        w_inf = acc / a
        self.theta += w_inf * h + (self.omega - w_inf) * (1.0 - phi) / a
        self.omega = w_inf + (self.omega - w_inf) * phi
