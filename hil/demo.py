"""`make demo`: the project's main job on the embedded default.

Until the TCU lands this is the plant-only demonstration (hil.plant_demo).
"""
import sys

from hil.plant_demo import main

if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
