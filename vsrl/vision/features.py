"""Feature extraction from pixels: blob detection, then point identities.

``detect_blobs`` (blobs.py) turns an image into unlabelled centroids; ``PointTracker``
(tracker.py) gives each centroid the index of the model point it images. Together they
produce the measured ``s`` of Eq 1 in the project's fixed point order.
"""

from .blobs import detect_blobs, otsu_threshold, to_grey
from .tracker import PointTracker

__all__ = ["detect_blobs", "otsu_threshold", "to_grey", "PointTracker"]
