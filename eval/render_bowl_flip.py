"""The first frames of one scene with the target bowl upright and upside down (docs/upside_down_base.png).

    uv run python eval/render_bowl_flip.py docs/upside_down_base.png
Columns: upright, flipped; rows: scene camera, wrist camera; the blue bowl is the target (seed 3).
"""

import sys

import numpy as np
from PIL import Image
from render_anomalies import views

if __name__ == "__main__":
    columns = [views(None, 0), views([{"type": "bowl_upside_down", "at_start": 1.0}], 0)]
    grid = np.concatenate([np.concatenate([v["scene"], v["wrist"]], axis=0) for v in columns], axis=1)
    Image.fromarray(grid).resize((grid.shape[1] * 2, grid.shape[0] * 2), Image.NEAREST).save(sys.argv[1])
