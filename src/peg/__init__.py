"""peg: Planning Goals for Exploration (PEG), pixel PEG and Novelty-Search goal picking."""

import os

# libgomp's default wait policy makes PyTorch's small CPU ops up to 30x slower on this kind of
# VM whenever another process competes for the cores (docs/results/speed.md). It must be set
# before torch is imported; a user's own setting wins.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
