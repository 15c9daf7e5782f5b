"""``sb3-eil teleop``: the learner drives in a pygame window and a person takes over with the keyboard.

``sb3-eil teleop --algo eil --env sb3_eil/RightTurn-v0`` runs the env at real time (``--fps``,
default the env's ``render_fps``), the learner acting. Holding a control key of the env's key
map (:mod:`sb3_eil.experts.keyboard`) takes control; letting go hands it back. A panel beside
the frame shows who is in control, the iteration and the takeovers so far. It also shows the
learner's cost ``Q(s, a)`` of its chosen action (lower is better) and the keys.

Each episode is one iteration of ``model.learn(n_iterations=1, reset_num_timesteps=False)``,
with the keyboard gate in the wrapper. The episode is labelled and aggregated, and the model
refits on all data before the next one starts: the paper's batch setting. With ``--online`` the
refit runs in a worker thread while the next episode is driven on the previous weights
(:class:`~sb3_eil.common.interactive.BackgroundRefit`). ``--data-dir`` keeps every closed
episode's rows. A later run with the same folder resumes them: the new model fits them before
the learner drives.

At start the session prints the keys, what it resumed, and where it keeps its data. It warns
when nothing will be kept: no ``--data-dir`` and no ``--save``. The quit key and the window's
close button end the episode (kept) and the session. Ctrl-C and SIGTERM stop it at once. The
episode in progress is kept as truncated, and the model saved (``--save``). The command exits
with ``128 +`` the signal's number. SIGTERM is Python's to handle, not SDL's, which would turn
it into a window QUIT event. So the handler is set before the window opens.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Iterable
from typing import TYPE_CHECKING, Any

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3.common.callbacks import BaseCallback, CallbackList

from sb3_eil.algorithms import ALGOS
from sb3_eil.cli.demo import TABLE_HEADER, IterationPrinter
from sb3_eil.cli.signals import stop_signals_as_interrupts, stop_signals_ignored, stopped_how
from sb3_eil.common.checks import Refit
from sb3_eil.common.interactive import BackgroundRefit, EndEpisodeOnRequest
from sb3_eil.config import ConfigError
from sb3_eil.experts.base import masked_argmin
from sb3_eil.experts.keyboard import KeyboardExpert, pygame  # pygame imported there, its banner hidden
from sb3_eil.experts.registry import make_env
from sb3_eil.wrappers.intervention import InterventionWrapper

if TYPE_CHECKING:
    from sb3_eil.common.intervention_algorithm import InterventionAlgorithm

#: Frames per second when the env's metadata has no ``render_fps``.
DEFAULT_FPS = 30
#: Frames per second while paused (the window still answers, ``--fps 0`` or not).
PAUSED_FPS = 30
#: Width of the panel beside the env's frame (px).
PANEL_WIDTH = 400
#: The session's own keys, shown under the key map's.
SESSION_KEYS = ("p: pause / resume", "r: end the episode (reset)", "escape: quit (the episode is kept)")

#: Where the window's events come from: ``pygame.event.get`` (a test posts its own first).
EventSource = Callable[[], Iterable[Any]]


def learner_choice(model: InterventionAlgorithm, obs: Any, action_mask: np.ndarray | None) -> tuple[int, float]:
    """The learner's greedy action in one observation and its cost ``Q(s, a)``.

    :param model: the model
    :param obs: one observation, batched (a VecEnv's, one env)
    :param action_mask: the available actions, or None
    """
    tensor, _ = model.policy.obs_to_tensor(obs)
    with th.no_grad():
        costs = model.policy(tensor)[0].cpu().numpy()
    action = masked_argmin(costs, action_mask)
    return action, float(costs[action])


class TeleopWindow:
    """The pygame window: the env's frame, with a text panel beside it, at ``fps`` frames per second.

    :param caption: the window's title
    :param fps: frames per second (0: as fast as possible)
    """

    def __init__(self, caption: str, fps: int) -> None:
        pygame.display.init()
        pygame.font.init()
        self.caption = caption
        self.fps = fps
        self.font = pygame.font.Font(None, 24)  # pygame's own font: no system font needed
        self.clock = pygame.time.Clock()
        self.screen: Any = None

    def draw(self, frame: np.ndarray | None, lines: list[tuple[str, tuple[int, int, int]]]) -> None:
        """Show one frame and the panel's lines (text, colour).

        :param frame: the env's RGB frame ``(H, W, 3)``, or None
        :param lines: the panel's text lines and their colours
        """
        line_height = self.font.get_linesize()
        width, height = (frame.shape[1], frame.shape[0]) if frame is not None else (0, 0)
        size = (width + PANEL_WIDTH, max(height, (len(lines) + 2) * line_height))
        if self.screen is None or self.screen.get_size() != size:
            self.screen = pygame.display.set_mode(size)
            pygame.display.set_caption(self.caption)
        self.screen.fill((24, 24, 28))
        if frame is not None:
            self.screen.blit(pygame.surfarray.make_surface(np.ascontiguousarray(frame.transpose(1, 0, 2))), (0, 0))
        for row, (text, colour) in enumerate(lines):
            self.screen.blit(self.font.render(text, True, colour), (width + 12, 10 + row * line_height))
        pygame.display.flip()

    def tick(self, fps: int | None = None) -> None:
        """Wait for the next frame's time (real time).

        :param fps: frames per second (default: the window's)
        """
        self.clock.tick(self.fps if fps is None else fps)

    def close(self) -> None:
        """Close the window."""
        pygame.display.quit()


WHITE, GREY, YELLOW, GREEN = (235, 235, 235), (150, 150, 160), (250, 200, 60), (110, 220, 120)


class TeleopSession(BaseCallback):
    """The callback of every ``learn`` call of a session, run after each step.

    It draws the frame and the panel, waits for real time and reads the window's events: the keys
    for the next step.

    :param wrapper: the env's ``InterventionWrapper`` (its frame, counters and mode)
    :param expert: the keyboard expert that the events drive
    :param end_episode: ends the episode on the reset and quit keys
    :param window: the window
    :param events: where the events come from (``pygame.event.get``)
    :param refits: the background refits of ``--online`` (None: refits between episodes)
    :param title: the panel's first line
    """

    model: InterventionAlgorithm

    def __init__(
        self,
        wrapper: InterventionWrapper,
        expert: KeyboardExpert,
        end_episode: EndEpisodeOnRequest,
        window: TeleopWindow,
        events: EventSource,
        refits: BackgroundRefit | None,
        title: str,
    ) -> None:
        super().__init__()
        self.wrapper, self.expert, self.end_episode = wrapper, expert, end_episode
        self.window, self.events, self.refits, self.title = window, events, refits, title
        self.paused = self.quitting = self.closed_since_quit = False
        self.refitting = False
        self.episode_step = 0
        self.cost: float | None = None
        self.expert_in_control = False

    # -- what the panel says ------------------------------------------------------------------------
    def lines(self) -> list[tuple[str, tuple[int, int, int]]]:
        """The panel: control, iteration, takeovers, the learner's cost, the refit, the keys."""
        model = self.model
        demonstrating = model.episodes.demonstrating(0) if model.episodes else False
        iteration = sum(not h["demonstration"] for h in model.history) + 1
        you = self.expert_in_control or self.wrapper.mode == "expert"
        lines = [
            (self.title, WHITE),
            ("in control: YOU" if you else "in control: the learner", YELLOW if you else GREEN),
            (f"{'demonstration' if demonstrating else f'iteration {iteration}'}, step {self.episode_step}", WHITE),
            (f"takeovers so far: {self.wrapper.takeovers}", WHITE),
            (
                "learner's cost Q(s, a): " + ("-" if self.cost is None else f"{self.cost:.3f}") + " (lower: surer)",
                WHITE,
            ),
        ]
        if self.refits is not None and self.refits.running:
            lines.append(("refitting in the background (acting on the previous weights)", GREY))
        if self.refitting:
            lines.append(("refitting on all data...", GREY))
        if self.paused:
            lines.append(("PAUSED (p resumes)", YELLOW))
        lines.append(("", WHITE))
        lines.append((f"keys ({self.expert.key_map.name}):", WHITE))
        lines += [(text, GREY) for text in (*self.expert.key_map.legend(), *SESSION_KEYS)]
        return lines

    # -- the frame loop --------------------------------------------------------------------------------
    def draw(self) -> None:
        """Draw the env's frame and the panel."""
        frame = self.wrapper.render()
        self.window.draw(frame if isinstance(frame, np.ndarray) else None, self.lines())

    def _frame(self, fps: int | None = None) -> None:
        self.draw()
        self.window.tick(fps)
        self.poll()

    def poll(self) -> None:
        """Read the window's events: the session's keys here, the control keys to the expert."""
        for event in self.events():
            key = getattr(event, "key", None) if event.type == pygame.KEYDOWN else None
            if event.type == pygame.QUIT or key == pygame.K_ESCAPE:
                self.quit()
            elif key == pygame.K_p:
                self.paused = not self.paused
            elif key in (pygame.K_r, pygame.K_BACKSPACE):
                self.end_episode.request()
            elif event.type == pygame.WINDOWFOCUSLOST:  # the keys' KEYUP will not come
                self.expert.release_all()
            else:
                self.expert.handle(event)

    def quit(self) -> None:
        """End the episode (kept, as a truncation) and the session after it."""
        self.quitting, self.paused = True, False
        self.end_episode.request()

    def _on_rollout_start(self) -> None:
        self.refitting = False
        self._frame()

    def _on_step(self) -> bool:
        if self.quitting and self.closed_since_quit:  # a new episode after the quit: not started
            return False
        info, done = self.locals["infos"][0], bool(self.locals["dones"][0])
        self.expert_in_control = bool(info["intervened"])
        self.episode_step = 0 if done else self.episode_step + 1
        if self.refits is not None:
            self.refits.after_step(done)
        mask = np.asarray(self.wrapper.get_wrapper_attr("action_masks")(), bool) if "action_mask" in info else None
        self.cost = learner_choice(self.model, self.locals["new_obs"], mask)[1]
        self.closed_since_quit = self.quitting and done
        self._frame()
        while self.paused:
            self._frame(PAUSED_FPS)
        return True

    def _on_rollout_end(self) -> None:
        self.refitting = self.refits is None
        self.draw()


def teleop(
    algo: str,
    env_id: str,
    fps: int | None = None,
    online: bool = False,
    data_dir: str | None = None,
    max_episodes: int | None = None,
    max_episode_steps: int | None = None,
    demo_episodes: int = 0,
    seed: int = 0,
    save: str | None = None,
    events: EventSource | None = None,
    refit: Refit = "auto",
) -> InterventionAlgorithm:
    """Run a teleop session: the learner drives, a person takes over; one iteration per episode.

    :param algo: a key of :data:`~sb3_eil.algorithms.ALGOS`
    :param env_id: a Gymnasium id whose env renders ``rgb_array`` frames
    :param fps: frames (env steps) per second; 0 as fast as possible; None the env's ``render_fps``
    :param online: refit in a worker thread while the next episode runs (:class:`BackgroundRefit`)
    :param data_dir: keep every closed episode's rows there; the rows already there are resumed
    :param max_episodes: stop after this many iterations (None: until the quit key)
    :param max_episode_steps: a time limit on the env's episodes (None: the env's own)
    :param demo_episodes: episodes the person drives first, the demonstration (``n_demo_episodes``)
    :param seed: the model's seed
    :param save: save the model there at the end
    :param events: the event source (default ``pygame.event.get``)
    :param refit: the model's ``refit`` (``"auto"``: L-BFGS for a head linear in its weights, else
        epochs until the loss stops improving; docs/algorithms.md, "The refit")
    :return: the model
    """
    try:
        limit = {} if max_episode_steps is None else {"max_episode_steps": max_episode_steps}
        env = make_env(env_id, render_mode="rgb_array", **limit)
    except gym.error.Error as error:
        raise ConfigError(f"--env {env_id!r}: {error}") from error
    end_episode = EndEpisodeOnRequest(env)
    try:
        expert = KeyboardExpert.for_env(env)
        wrapper = InterventionWrapper(end_episode, expert, expert.gate())
        model = ALGOS[algo](
            wrapper, data_dir=data_dir, n_demo_episodes=demo_episodes, seed=seed, refit=refit, num_threads=None
        )  # num_threads: the command has set torch's threads
    except ValueError as error:  # an env without a key map, a data folder of another env (DataDirError)
        env.close()
        raise ConfigError(str(error)) from error
    print(start_message(expert, model, data_dir, save), flush=True)
    if data_dir is None and save is None:
        print(NOTHING_KEPT, file=sys.stderr, flush=True)
    refits = BackgroundRefit(model) if online else None
    title = f"{type(model).__name__} on {env_id}" + (" (online refits)" if online else "")
    iterations = 0
    try:
        # Python's SIGTERM handler set before the window opens: SDL leaves it alone (it would turn
        # SIGTERM into a window QUIT event), and SIGTERM stops the session as Ctrl-C does
        with stop_signals_as_interrupts():
            window = TeleopWindow(f"sb3-eil teleop: {type(model).__name__} on {env_id}", _fps(env, fps))
            session = TeleopSession(wrapper, expert, end_episode, window, events or pygame.event.get, refits, title)
            callback = CallbackList([IterationPrinter(), session])
            print(TABLE_HEADER, flush=True)
            try:
                if refits is not None and model.replay_buffer.size():  # resumed rows: fitted while the learner drives
                    refits.start(model.replay_buffer.size())
                while not session.quitting and (max_episodes is None or iterations < max_episodes):
                    if refits is None:
                        model.learn(n_iterations=1, reset_num_timesteps=False, callback=callback)
                    else:
                        with refits.deferred():
                            model.learn(n_iterations=1, reset_num_timesteps=False, callback=callback)
                        refits.start(model.history[-1]["steps"] if model.history else 1)
                    iterations += 1
                if refits is not None:
                    refits.wait()
            finally:
                window.close()
                wrapper.close()
    except KeyboardInterrupt as error:  # learn() kept the episode in progress (as truncated)
        if save is not None:
            with stop_signals_ignored():  # a second signal must not cut the save short
                model.save(save)
        print(f"\n{stopped_how(error)}: {kept_message(model, data_dir, save)}", flush=True)
        raise
    if save is not None:
        model.save(save)
    return model


#: What teleop says at start when neither ``--data-dir`` nor ``--save`` is given.
NOTHING_KEPT = (
    "warning: nothing of this session will be kept when it ends: pass --data-dir DIR to keep every "
    "episode's rows (a later session resumes them), --save FILE to keep the model, or both"
)


def start_message(expert: KeyboardExpert, model: InterventionAlgorithm, data_dir: str | None, save: str | None) -> str:
    """What teleop prints at start: the keys, what is resumed, and where the session is kept.

    :param expert: the keyboard expert (its key map)
    :param model: the model, its data folder's rows resumed
    :param data_dir: the data folder, or None
    :param save: where the model is saved at the end, or None
    """
    lines = [f"keys ({expert.key_map.name}):", *(f"  {text}" for text in (*expert.key_map.legend(), *SESSION_KEYS))]
    if data_dir is not None:
        buffer = model.replay_buffer
        if buffer.episodes_read:
            lines.append(
                f"resumed {buffer.episodes_read} episodes ({buffer.size()} rows to train on) from {data_dir}: "
                "the model fits them before the learner drives"
            )
        lines.append(f"every episode's rows are kept in {data_dir}")
    if save is not None:
        lines.append(f"the model is saved in {save} at the end")
    return "\n".join(lines)


def kept_message(model: InterventionAlgorithm, data_dir: str | None, save: str | None) -> str:
    """What an interrupted session says it kept: the episodes, the one in progress too, and the model.

    :param model: the model
    :param data_dir: the data folder, or None
    :param save: where the model is saved, or None
    """
    kept = [f"{len(model.history)} iterations, the episode in progress kept as truncated"]
    if data_dir is not None:
        kept.append(f"every episode's rows are in {data_dir}")
    if save is not None:
        kept.append(f"the model is saved in {save}")
    if data_dir is None and save is None:
        kept.append("nothing written (no --data-dir, no --save)")
    return "; ".join(kept)


def _fps(env: gym.Env, fps: int | None) -> int:
    """``--fps``, else the env's real time (its ``render_fps``), else :data:`DEFAULT_FPS`."""
    if fps is not None:
        return fps
    return round(env.metadata.get("render_fps") or DEFAULT_FPS)


def run(args: argparse.Namespace) -> None:
    """``sb3-eil teleop`` with its parsed arguments (:func:`sb3_eil.cli.parsers.add_teleop`).

    :param args: the parsed arguments
    """
    teleop(
        args.algo,
        args.env,
        fps=args.fps,
        online=args.online,
        data_dir=args.data_dir,
        max_episodes=args.max_episodes,
        max_episode_steps=args.max_episode_steps,
        demo_episodes=args.demo_episodes,
        seed=args.seed,
        save=args.save,
        refit=args.refit,
    )
