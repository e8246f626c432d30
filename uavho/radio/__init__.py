"""Radio maps: antenna, pathloss, city and the heatmap builder (docs/radio.md, docs/radio.md)."""

from ..config import check_los_mode
from ..heatmap import Heatmap
from .builder import build_heatmap, cell_table, gaussian_field
from .city import city_raster, load_raster, p1410_city

__all__ = ["Heatmap", "build_heatmap", "cell_table", "check_los_mode", "gaussian_field",
           "city_raster", "load_raster", "p1410_city"]
