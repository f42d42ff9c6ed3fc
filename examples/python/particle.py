"""The particle of §6.1 (Armesto et al., IJRR 2018) from numpy arrays.

Two demonstrations of a point circling the origin at constant speed, each confined to a plane
through the origin at ±60° to the y axis. capl learns each plane's constraint (Φ_A = I, b = 0),
one policy common to both (eq 45: linear in x, no bias), and runs the policy on a plane it
never saw. Prints the learnt normals and the rollout's radius; with matplotlib installed and
an output path given, plots training data and rollout.

    python examples/python/particle.py [figure.png]
"""

import sys

import numpy as np

import capl


def circle(normal, samples=500, period=5.0):
    """One revolution on the unit circle in the plane of `normal`, from [1, 0, 0]."""
    n = np.asarray(normal, dtype=float)
    e1 = np.array([1.0, 0.0, 0.0])
    e2 = np.cross(n, e1)
    omega = 2 * np.pi / period
    th = omega * 0.01 * np.arange(samples)
    x = np.outer(np.cos(th), e1) + np.outer(np.sin(th), e2)
    u = omega * (np.outer(np.cos(th), e2) - np.outer(np.sin(th), e1))
    return x, u


def main(figure=None):
    s60, c60 = np.sin(np.radians(60)), np.cos(np.radians(60))
    normals = [[0.0, -s60, c60], [0.0, s60, c60]]
    demos = [circle(n) for n in normals]

    # One constraint per demonstration: A = w_A (Φ_A = I), b = 0, s = 1.
    constraints = [capl.learn_constraint(x, u, s=1) for x, u in demos]
    for k, c in enumerate(constraints):
        print(f"plane {k + 1}: w_A = {np.round(c.w_a[0], 3)} (true normal {np.round(normals[k], 3)}, either sign)")

    # One policy for both (eq 45), fitted to the null-space parts of the actions (eq 24).
    xs, us = [x for x, _ in demos], [u for _, u in demos]
    policy = capl.fit_policy(xs, us, constraints, bias=False)
    for (x, u), c in zip(demos, constraints):
        costs = policy.costs(x, u, c)
        print(f"  J = {costs['J']:.2e}, J1 = {costs['J1']:.2e}, J2 = {costs['J2']:.2e}")

    # A plane never demonstrated: the x-y plane (normal z). Its constraint, learnt from a
    # short stretch of motion on it, projects the policy: x' = N π(x).
    x_new, u_new = circle([0.0, 0.0, 1.0], samples=50)
    c_new = capl.learn_constraint(x_new, u_new, s=1)
    def f(x):
        return c_new.N(x) @ policy.evaluate(x)

    x = np.array([1.0, 0.0, 0.0])
    dt, path = 0.01, [x]
    for _ in range(500):  # one period, fourth-order Runge-Kutta
        k1 = f(x)
        k2 = f(x + dt / 2 * k1)
        k3 = f(x + dt / 2 * k2)
        k4 = f(x + dt * k3)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        path.append(x)
    path = np.array(path)
    radius = np.linalg.norm(path, axis=1)
    print(f"rollout on the new plane: radius {radius.mean():.3f} ± {radius.std():.3f}, "
          f"height |z| <= {np.abs(path[:, 2]).max():.1e}")

    if figure:
        try:
            import matplotlib

            matplotlib.use("Agg")
            import matplotlib.pyplot as plt
        except ImportError:
            print("matplotlib is not installed: no figure")
            return
        ax = plt.figure().add_subplot(projection="3d")
        for k, (xd, _) in enumerate(demos):
            ax.plot(*xd[::5].T, ".", ms=2, label=f"demonstration {k + 1}")
        ax.plot(*path.T, label="policy on a new plane")
        ax.legend()
        plt.savefig(figure, dpi=100)
        print(f"wrote {figure}")


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else None)
