# The tests import nighthawk_spot from this folder whichever directory pytest starts in (the
# project's test command runs from the repository root).
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
