import sys
from pathlib import Path

# the kinematics tests' model helpers (custom conventions, a prismatic joint)
sys.path.insert(0, str(Path(__file__).parents[1] / "kinematics"))
