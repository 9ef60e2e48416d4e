#!/usr/bin/env python3
"""Discrete stability limit of the Euler-discretised linear ESO in the loop.

docs/physics.md (section "ADRC") cites this: controller-proc refuses
ωo·h > 0.4 at validation, and this script shows where the closed loop of
the explicit Euler ESO with the bandwidth-parameterised control law
actually goes unstable at h = 1 ms.

Plant: the double integrator ÿ = b0·u with zero-order hold (b0 = 1; the
limit does not depend on b0 because the control law divides by it).
ESO: z1 += h(z2 − β1 e), z2 += h(z3 − β2 e + b0 u), z3 += h(−β3 e),
e = z1 − y, β = (3ωo, 3ωo², ωo³). Control: u = (−kp z1 − kd z2 − z3)/b0,
kp = ωc², kd = 2ωc. Three variants of when the control reads the estimate:

- current: the ESO updates with y(k) and u(k−1), the control uses the new z;
- previous: the control uses z(k), then the ESO updates with y(k) and u(k);
- previous + 1 tick: as previous, and the plant applies u one tick late.

Prints, per ωo/ωc, the first ωo·h (in steps of 0.001) at which the
closed-loop spectral radius reaches 1. Needs numpy (the test venv has it:
$QUADRIG_VENV/bin/python scripts/eso-stability.py).
"""

import numpy as np

H = 1e-3


def closed_loop(wo, wc, variant):
    kp, kd = wc * wc, 2 * wc
    b1, b2, b3 = 3 * wo, 3 * wo * wo, wo**3

    def eso(z1, z2, z3, y, u):
        e = z1 - y
        return (z1 + H * (z2 - b1 * e), z2 + H * (z3 - b2 * e + u), z3 - H * b3 * e)

    def step(s):
        # State: y, v, z1, z2, z3, u(k−1) (the held or delayed command).
        y, v, z1, z2, z3, held = s
        if variant == "current":
            z1, z2, z3 = eso(z1, z2, z3, y, held)
            u = -kp * z1 - kd * z2 - z3
            applied = u
        else:
            u = -kp * z1 - kd * z2 - z3
            z1, z2, z3 = eso(z1, z2, z3, y, u)
            applied = held if variant == "previous + 1 tick" else u
        return np.array(
            [y + H * v + H * H / 2 * applied, v + H * applied, z1, z2, z3, u]
        )

    return np.column_stack([step(column) for column in np.eye(6)])


def first_unstable(ratio, variant):
    woh = 0.001
    while woh < 3:
        wo = woh / H
        if max(abs(np.linalg.eigvals(closed_loop(wo, wo / ratio, variant)))) >= 1:
            return woh
        woh += 0.001
    return float("nan")


VARIANTS = ["current", "previous", "previous + 1 tick"]
print("| ωo/ωc | " + " | ".join(VARIANTS) + " |")
print("|---:|" + "---:|" * len(VARIANTS))
for ratio in [3, 4, 5, 10]:
    cells = [f"{first_unstable(ratio, v):.3f}" for v in VARIANTS]
    print(f"| {ratio} | " + " | ".join(cells) + " |")
