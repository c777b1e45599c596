"""A hand-written energy-pumping swing-up for the SARSA tests: it hands the ball off to the
analytic catch and the catch lands it, so a test can cover both phases without learning."""
import numpy as np

#: the settings the rule was written for (no centring term of the episode's own, the hand-off
#: as soon as the slack ball's apex is 3 cm above the rim)
PUMPING_OPTIONS = {"centring.kp": 0.0, "centring.kd": 0.0, "catch.apex_margin": 0.03}


def pumping(ep):
    """Make ``ep``'s agent choose, in place of the table, the action nearest to
    u = -3 sign(phid cos phi) - 5 x - 2 xd (m/s^2) from the continuous state behind each
    decision; returns ``ep``."""
    def act(s, explore=True):
        x, xd, phi, phid = ep.state
        u = -3.0 * np.sign(phid * np.cos(phi)) - 5.0 * x - 2.0 * xd
        return int(np.argmin(np.abs(ep.accel - u)))
    ep.agent.act = act
    return ep
