"""Controllers by their policy name, as ``mani-assembly evaluate``, ``rollout`` and the benches act with them: the
scripted ones (the motion tracker, the two floors), a checkpoint (``ppo:``) or the hybrid (``hybrid:``)."""

from __future__ import annotations

from mani_assembly import protocol


class Controller:
    """One way of acting in an insertion task, by its policy name (:data:`protocol.POLICY_KINDS`).

    ``wrap(env)`` puts the observation wrapper a checkpoint was trained with around the env (scripted controllers
    act in the world frame and need none); ``reset(seed)`` starts an episode (the ``random`` floor draws from the
    episode's seed); ``controller(env, obs) -> action`` acts. The scripted controllers and the hybrid's switch read
    only the observable view of the task (:class:`~mani_assembly.control.observed.ObservedInsertion`); a checkpoint
    reads only its observation.
    """

    def __init__(self, policy: str, tracker_config=None):
        protocol.check_policy(policy)
        self.policy = policy
        self.kind, _, path = policy.partition(":")
        self.model, self.config = (None, {})
        if self.kind in protocol.CHECKPOINT_KINDS:
            from mani_assembly.policies import load_policy

            self.model, self.config = load_policy(path)
        self._act = self._build(tracker_config)

    def _build(self, tracker_config):
        from mani_assembly.control.hybrid import HybridController
        from mani_assembly.control.motion_tracking import MotionTracker
        from mani_assembly.control.scripted import BlindPush, RandomActions

        scripted = {
            "motion_tracking": lambda: MotionTracker(tracker_config),
            "blind_push": BlindPush,
            "random": RandomActions,
        }
        if self.kind in scripted:
            self.state = scripted[self.kind]()
            return lambda env, obs: self.state(env)
        if self.kind == "ppo":
            self.state = None
            return lambda env, obs: self.model.act(obs)
        self.state = HybridController(self.model.act, tracker=MotionTracker(tracker_config))
        return self.state

    def wrap(self, env):
        if self.kind not in protocol.CHECKPOINT_KINDS:
            return env
        from mani_assembly.wrappers import EquivariantWrapper, GlobalWrapper

        return (GlobalWrapper if self.config.get("variant") == "global" else EquivariantWrapper)(env)

    def reset(self, seed: int | None = None) -> None:
        if self.state is not None:
            self.state.reset(seed)

    def __call__(self, env, obs):
        return self._act(env, obs)
