import os

import torch as th
from hypothesis import settings

# Repeatable in CI: the same examples every run, and no timing.
settings.register_profile("ci", derandomize=True, deadline=None, max_examples=200)
settings.load_profile("ci")

# highway-env renders blank frames with the "dummy" driver; "offscreen" works headless.
os.environ.setdefault("SDL_VIDEODRIVER", "offscreen")

# Small networks: one thread is faster, and immune to a busy second core.
th.set_num_threads(1)
