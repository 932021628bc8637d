"""The audit's uncertain plant (session 31): m x'' = -c x' - x - x^3 + kt u + w, with m = 1 in
[0.7, 1.4] and c = 0.5 in [0.2, 1.0] for the design, kt = 2, the law
u = m (9 (yd - x1) - 6 x2)/kt + (c x2 + x1 + x1^3)/kt, p0 = 5, and a [simulation] of a step
yd = 0.3 with a unit load from t = 2 on a true plant m = 1.3, c = 0.3."""


def uncertain_model(name: str, t_final: float, *, domain: bool = False, more: str = "") -> str:
    """The model's text: ``domain`` adds x1 in [-1, 1], x2 in [-2, 2]; ``more`` goes into the
    [simulation] table (compare, noise, seed)."""
    box = '[domain]\nx1 = [-1.0, 1.0]\nx2 = [-2.0, 2.0]\n' if domain else ""
    return f"""name = "{name}"
states = ["x1", "x2"]
[parameters]
m = {{ value = 1.0, range = [0.7, 1.4] }}
c = {{ value = 0.5, range = [0.2, 1.0] }}
kt = 2.0
[dynamics]
f = ["x2", "(-c*x2 - x1 - x1**3)/m"]
g1 = ["0", "kt/m"]
g2 = ["0", "1/m"]
h = "x1"
[observer]
p0 = 5.0
disturbance_rate = 1.0
{box}[controller]
references = ["yd"]
alpha = "m*(9*(yd - x1) - 6*x2)/kt + (c*x2 + x1 + x1**3)/kt"
[simulation]
t_final = {t_final}
dt = 0.01
x0 = [0.0, 0.0]
references = {{ yd = "0.3" }}
plant = {{ m = 1.3, c = 0.3 }}
{more}[simulation.disturbance]
t = [0.0, 2.0, 2.1, {t_final}]
w = [0.0, 0.0, 1.0, 1.0]
"""
