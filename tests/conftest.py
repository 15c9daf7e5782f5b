import os

from hypothesis import settings

# Repeatable in CI: the same examples every run, and no timing.
settings.register_profile("ci", derandomize=True, deadline=None, max_examples=200)
settings.load_profile("ci")

os.environ.setdefault("SDL_VIDEODRIVER", "offscreen")
