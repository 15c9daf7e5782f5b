"""Pieces for a loop with a person in it: an episode ended on request, and refits in a worker thread.

``sb3-eil teleop`` uses both. A robot's own loop can use them the same way (docs/teleop.md).
"""

from __future__ import annotations

import copy
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from typing import TYPE_CHECKING, Any, SupportsFloat

import gymnasium as gym
from stable_baselines3.common.logger import Logger

if TYPE_CHECKING:
    from sb3_eil.common.intervention_algorithm import InterventionAlgorithm
    from sb3_eil.common.policies import QPolicy

#: The settings under which the algorithm's own refit changes no weight and costs nothing.
#: That means no minibatch step, no return to the first weights, and no L-BFGS: L-BFGS evaluates
#: the loss over all rows once even when allowed no step.
NO_REFIT: dict[str, Any] = {"gradient_steps": 0, "n_epochs": None, "reinit": False, "refit": "minibatch"}


class EndEpisodeOnRequest(gym.Wrapper):
    """Truncates the episode at the next step after :meth:`request`.

    Put it under the ``InterventionWrapper``: that step is then an ordinary one. The episode
    closes as a truncation, so its data is kept and its last learner segment is GOOD.

    :param env: the env
    """

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.requested = False

    def request(self) -> None:
        """End the episode at the next step."""
        self.requested = True

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict[str, Any]]:
        self.requested = False
        return self.env.reset(seed=seed, options=options)

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        truncated = bool(truncated) or (self.requested and not terminated)
        self.requested = self.requested and not (terminated or truncated)
        return obs, reward, terminated, truncated, info


class BackgroundRefit:
    """Runs each refit on a copy of the model's policy in a worker thread.

    The learner keeps acting on the previous weights meanwhile. :meth:`swap_if_done`, called
    between steps in the main thread, loads the new weights and optimizer state. So torch never
    sees one module used by two threads. The buffer must not grow while a refit reads it:
    :meth:`after_step` waits for the refit when an episode ends, before its rows join.

    :param model: the model whose refits run in the background
    """

    def __init__(self, model: InterventionAlgorithm) -> None:
        self.model = model
        self.settings = {name: getattr(model, name) for name in NO_REFIT}
        self._thread: threading.Thread | None = None
        self._trained: InterventionAlgorithm | None = None
        self._error: BaseException | None = None
        #: the policy the worker refits: one object, so the hinge cache (keyed by it) is kept
        self._worker: QPolicy | None = None

    @contextmanager
    def deferred(self) -> Iterator[None]:
        """While ``learn`` runs, its own refit takes no gradient step: the worker takes them."""
        for name, value in NO_REFIT.items():
            setattr(self.model, name, value)
        try:
            yield
        finally:
            for name, value in self.settings.items():
                setattr(self.model, name, value)

    @property
    def running(self) -> bool:
        """Whether a refit is in progress."""
        return self._thread is not None and self._thread.is_alive()

    def start(self, collected: int) -> None:
        """Refit a copy of the policy on all aggregated data, in a worker thread.

        :param collected: env steps of the iteration (for ``gradient_steps=-1``)
        """
        self.wait()
        trainer = copy.copy(self.model)  # shares the buffer; its policy and logger are its own
        for name, value in self.settings.items():
            setattr(trainer, name, value)
        if self._worker is None:
            self._worker = copy.deepcopy(self.model.policy)  # with its optimizer and its state
        else:  # the model's weights may have moved since (the best iterate on validation)
            self._worker.load_state_dict(self.model.policy.state_dict())
            self._worker.optimizer.load_state_dict(copy.deepcopy(self.model.policy.optimizer.state_dict()))
        trainer.policy = self._worker
        trainer.set_logger(Logger(None, []))  # the model's logger is written by the main thread
        self._thread = threading.Thread(target=self._refit, args=(trainer, collected), daemon=True)
        self._thread.start()

    def _refit(self, trainer: InterventionAlgorithm, collected: int) -> None:
        try:
            trainer.train(trainer._gradient_steps(collected), trainer.batch_size)
            self._trained = trainer
        except BaseException as error:  # raised in the main thread by the next swap
            self._error = error

    def swap_if_done(self) -> bool:
        """Load the refitted weights into the model if the refit has ended.

        :return: whether it did
        """
        if self._thread is None or self._thread.is_alive():
            return False
        self._thread = None
        if self._error is not None:
            error, self._error = self._error, None
            raise RuntimeError("the background refit failed") from error
        trained, self._trained = self._trained, None
        assert trained is not None
        self.model.policy.load_state_dict(trained.policy.state_dict())
        self.model.policy.optimizer.load_state_dict(trained.policy.optimizer.state_dict())
        self.model._n_updates = trained._n_updates
        return True

    def wait(self) -> None:
        """Wait for a running refit to end and swap its weights in."""
        if self._thread is not None:
            self._thread.join()
        self.swap_if_done()

    def after_step(self, done: bool) -> None:
        """Swap in new weights between two steps; at an episode's end, wait for the refit first.

        :param done: the step ended the episode, whose rows join the buffer next
        """
        if done:
            self.wait()
        else:
            self.swap_if_done()
