"""Annotated frames: the particles are drawn where they are, heavier ones larger."""

import numpy as np

from jaxsal.video import _PARTICLE, draw_frame


def _dots(img):
    return np.all(img == np.array(_PARTICLE, np.uint8), axis=-1)


def test_particles_drawn_at_their_centres_sized_by_weight():
    frame = np.zeros((40, 60, 3), np.uint8)
    box = (40.0, 25.0, 10.0, 10.0)  # away from both dots
    cloud = np.array([[10.0, 10.0, 5.0, 5.0], [30.0, 12.0, 5.0, 5.0], [np.nan, 3.0, 5.0, 5.0]])
    plain = draw_frame(frame, box)
    assert not _dots(plain).any()
    img = draw_frame(frame, box, particles=cloud[:, :2], particle_weights=np.array([0.9, 0.1, 0.0]))
    dots = _dots(img)
    heavy, light = dots[5:16, 5:16].sum(), dots[7:18, 25:36].sum()
    assert dots[10, 10] and dots[12, 30]
    assert heavy > light > 0 and heavy + light == dots.sum()  # the NaN particle is skipped
    # without weights every dot has the same (smallest) size; (N, 4) boxes work too
    even = _dots(draw_frame(frame, box, particles=cloud))
    assert even[5:16, 5:16].sum() == even[7:18, 25:36].sum() == light
