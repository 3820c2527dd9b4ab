"""Predictor node: `BallObservation`s in, `BallPrediction`s out (estimator + physics + dual LSTM)."""

from __future__ import annotations

from perception.observation import BallObservation
from prediction.predictor import Predictor, PredictorConfig
from ttbot.messages import Ack
from ttbot.nodes.base import LockstepNode
from ttbot.nodes.config import NodeConfig
from ttbot.transport import Bus, Queue


class PredictorNode(LockstepNode):
    """Feeds each observation to the `Predictor` and publishes its prediction."""

    name = "predictor"

    def __init__(self, bus: Bus, config: NodeConfig) -> None:
        super().__init__(bus, config)
        self.predictor = Predictor(PredictorConfig(mode=config.predictor))
        self.observations: Queue[BallObservation] = bus.queue("observation", BallObservation)
        self.acks = None if config.free else bus.queue("ack/perception", Ack)
        self.pred_pub = bus.publisher("prediction")

    def upstream(self) -> Queue[Ack] | Queue[BallObservation]:
        return self.acks if self.acks is not None else self.observations

    def new_trial(self, trial: int) -> None:
        self.predictor.reset()

    def step(self, up: Ack | BallObservation) -> bool:
        """Predict from the observation of this frame (lockstep: `up` is perception's Ack) or from `up`
        itself (free-running: every observation goes into the filter, in arrival order, but when some
        queued up while the last prediction was computed, one prediction is made, from the newest)."""
        if isinstance(up, BallObservation):
            backlog = self.observations.drain()
            for older in [up, *backlog][:-1]:
                self.predictor.observe(older.t, older.xyz, older.cov)
            obs = backlog[-1] if backlog else up
        else:
            if not up.has_data:
                return False
            got = self.take(self.observations, lambda o: o.seq == up.seq, f"observation of frame {up.seq}")
            if got is None:  # lost on the way (the `loss` fault): the filter goes on without it
                return False
            obs = got
        pred = self.predictor.update(obs.t, obs.seq, obs.xyz, obs.cov)
        if pred is None:
            return False
        self.pred_pub.put(pred)
        return True
