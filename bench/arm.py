"""A two-link planar arm (horizontal plane, no gravity), shared by the benchmarks.

States q1, q2, q1d, q2d; the input and the disturbance are torques on joint 2; h = q2, so
rho = 2 and n(x) = (M^-1(q))_22, which depends on q2.
"""
import sympy as sp

import dobc_sym

VALUES = dict(m1=1.0, m2=1.0, l1=1.0, r1=0.5, r2=0.5, I1=1 / 12, I2=1 / 12)


def arm_system(domain=True, p0=20.0):
    R = dict(real=True)
    q1, q2, q1d, q2d = sp.symbols("q1 q2 q1d q2d", **R)
    m1, m2, l1, r1, r2, I1, I2 = sp.symbols("m1 m2 l1 r1 r2 I1 I2", **R)
    a = I1 + I2 + m1 * r1**2 + m2 * (l1**2 + r2**2)
    b = m2 * l1 * r2
    d = I2 + m2 * r2**2
    c = sp.cos(q2)
    M = sp.Matrix([[a + 2 * b * c, d + b * c], [d + b * c, d]])
    Minv = M.inv()
    coriolis = sp.Matrix([-b * sp.sin(q2) * (2 * q1d * q2d + q2d**2), b * sp.sin(q2) * q1d**2])
    acc = -Minv * coriolis
    f = [q1d, q2d, acc[0], acc[1]]
    g = [0, 0, Minv[0, 1], Minv[1, 1]]
    params = {s: VALUES[s.name] for s in (m1, m2, l1, r1, r2, I1, I2)}
    dom = {q2: (-3.141592653589793, 3.141592653589793)} if domain else {}
    return dobc_sym.ControlAffineSystem(states=(q1, q2, q1d, q2d), f=f, g1=g, g2=g, h=q2,
                                        parameters=params, p0=p0, domain=dom, name="arm2")
