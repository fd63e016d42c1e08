"""The exit codes of every program (docs/interfaces.md): one meaning each, everywhere."""

from __future__ import annotations

EXIT_OK = 0
"""Success."""
EXIT_GOAL_FAILED = 1
"""The mission ran but failed its goal (e.g. did not converge)."""
EXIT_BAD_INPUT = 2
"""Bad input; the message names the file, the key and what is wrong."""
