#!/usr/bin/env python3
"""Fossen's REMUS 100 under the inputs of `shoal model remus100`: the reference the Models page
(docs/models.md) and the model tests compare Shoal's REMUS 100 with.

The vehicle is `remus100` of Fossen's Python Vehicle Simulator (github.com/cybergalactic/
PythonVehicleSimulator, commit c717e07), all 6 DOF, its own `dynamics()` with the rudder,
stern planes and propeller at zero; on top of it a constant surge force (the thrust that holds
1.5 m/s straight ahead) and a pure yaw moment (0.25, 0.5, 1 N m), both applied through its mass
matrix. `dynamics(..., sampleTime=1)` returns nu + nu_dot, so nu_dot is read off it and the
12 states (eta with Euler angles, nu) are integrated by RK4 at 0.01 s.

Prints, on stdout, a CSV of the turning circles (yaw_moment_nm, t_s, x_m, y_m, every 0.5 s)
and, on stderr, the thrust for 1, 1.5 and 2 m/s, the steady radius and rate of each turn and
the linearised surge/sway/yaw eigenvalues at 1.5 m/s.

    git clone https://github.com/cybergalactic/PythonVehicleSimulator /tmp/pvs
    git -C /tmp/pvs checkout c717e07
    pip install numpy
    PVS=/tmp/pvs/src python3 docs/models/fossen_remus100.py \
        > docs/models/fossen-remus100-turning.csv 2> docs/models/fossen-remus100.txt
"""
import math
import os
import sys
import types

import numpy as np

ROOT = os.path.join(os.environ["PVS"], "python_vehicle_simulator")
# Import the vehicle and the library modules it needs without the package's __init__ (which
# pulls in matplotlib for its plots).
for name, sub in [("python_vehicle_simulator", ""), ("python_vehicle_simulator.lib", "lib"),
                  ("python_vehicle_simulator.vehicles", "vehicles")]:
    module = types.ModuleType(name)
    module.__path__ = [os.path.join(ROOT, sub)]
    sys.modules[name] = module
from python_vehicle_simulator.lib.gnc import Rzyx, Tzyx  # noqa: E402
from python_vehicle_simulator.vehicles.remus100 import remus100  # noqa: E402

DT_S = 0.01
AUV = remus100()


def derivative(x, tau):
    """d/dt of [eta, nu] with the actuators at zero and the generalized force `tau` added."""
    eta, nu = x[:6], x[6:]
    nu_next, _ = AUV.dynamics(eta.copy(), nu.copy(), np.zeros(3), np.zeros(3), 1.0)
    nu_dot = (nu_next - nu) + AUV.Minv @ tau
    p_dot = Rzyx(eta[3], eta[4], eta[5]) @ nu[:3]
    angles_dot = Tzyx(eta[3], eta[4]) @ nu[3:]
    return np.concatenate([p_dot, angles_dot, nu_dot])


def rk4(x, tau):
    k1 = derivative(x, tau)
    k2 = derivative(x + 0.5 * DT_S * k1, tau)
    k3 = derivative(x + 0.5 * DT_S * k2, tau)
    k4 = derivative(x + DT_S * k3, tau)
    return x + DT_S / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)


def thrust_n(speed_mps):
    """The surge force that holds `speed_mps` straight ahead: M nu_dot's surge row at zero input."""
    x = np.zeros(12)
    x[6] = speed_mps
    nu_dot = derivative(x, np.zeros(6))[6:]
    return -(AUV.M @ nu_dot)[0]


def eigenvalues_per_s(speed_mps):
    """Eigenvalues of d(u, v, r)_dot / d(u, v, r) at straight running, by central differences."""
    tau = np.array([thrust_n(speed_mps), 0, 0, 0, 0, 0])
    x0 = np.zeros(12)
    x0[6] = speed_mps
    index = [6, 7, 11]
    jac = np.zeros((3, 3))
    for j, i in enumerate(index):
        h = 1e-6
        plus, minus = x0.copy(), x0.copy()
        plus[i] += h
        minus[i] -= h
        jac[:, j] = (derivative(plus, tau)[index] - derivative(minus, tau)[index]) / (2 * h)
    return sorted(np.linalg.eigvals(jac).real)


def turn(yaw_moment_nm, thrust, duration_s=400.0):
    """The track of a turn from 1.5 m/s straight ahead, and its steady radius and rate."""
    x = np.zeros(12)
    x[6] = 1.5
    tau = np.array([thrust, 0, 0, 0, 0, yaw_moment_nm])
    steps = int(round(duration_s / DT_S))
    every = int(round(0.5 / DT_S))
    track = []
    for k in range(steps + 1):
        if k % every == 0:
            track.append((k * DT_S, x[0], x[1]))
        if k < steps:
            x = rk4(x, tau)
    speed = math.hypot(x[6], x[7])
    rate = x[11]
    return track, speed / abs(rate), rate


def main():
    for u in (1.0, 1.5, 2.0):
        print(f"thrust at {u} m/s: {thrust_n(u):.4f} N", file=sys.stderr)
    print(f"eigenvalues at 1.5 m/s: {eigenvalues_per_s(1.5)}", file=sys.stderr)
    thrust = thrust_n(1.5)
    print("yaw_moment_nm,t_s,x_m,y_m")
    for n in (0.25, 0.5, 1.0):
        track, radius, rate = turn(n, thrust)
        print(f"turn at {n} N m: radius {radius:.3f} m, rate {rate:.5f} rad/s", file=sys.stderr)
        for t, x, y in track:
            print(f"{n},{t:.1f},{x:.4f},{y:.4f}")


if __name__ == "__main__":
    main()
