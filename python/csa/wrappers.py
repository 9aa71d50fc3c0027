"""A CSA correction around any policy."""

from __future__ import annotations

import gymnasium

from csa import _native


class CorrectionWrapper(gymnasium.Wrapper):
    """Deploys ``correction`` (from ``csa.Fit.correction``) on a ``csa`` environment: the
    observation correction acts on what the policy sees (the perceived object pixels, and
    the sensor frames in ``rgbd``, moved by its offset; with a delay lead, the state led
    through the commands in flight), the policy and dynamics corrections on the actions it
    sends, in the correction's command order, exactly as the Rust closed loop applies them.
    It takes effect from the next ``reset``.
    """

    def __init__(self, env: gymnasium.Env, correction: _native.Correction):
        super().__init__(env)
        self.correction = correction
        self.env.unwrapped.set_correction(correction)

    def close(self):
        self.env.unwrapped.set_correction(None)
        super().close()
