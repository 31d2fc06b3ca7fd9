"""The projector as a fullscreen window on a chosen display (pygame / SDL2).

After each image the window is flipped and the call waits ``settle_s`` seconds: the display's
refresh, the projector's own frame delay and its light settling, so the camera never sees a
half-drawn frame. Headless (CI): ``SDL_VIDEODRIVER=dummy``.
"""
from __future__ import annotations

import os
import time

import numpy as np

from geometry.errors import DeviceError
from .images import check_projector_image


class PygameProjector:
    """``rig.devices.Projector`` as a borderless fullscreen window.

    Parameters
    ----------
    display : int
        Display number (0 is the primary screen; the projector is usually 1).
    size : (int, int), optional
        Window size; default the display's desktop size.
    settle_s : float
        Wait after each flip before returning.
    fullscreen : bool
    """

    def __init__(self, display: int = 0, *, size=None, settle_s: float = 0.15, fullscreen: bool = True):
        os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
        import pygame

        self._pg = pygame
        try:
            pygame.display.init()
        except pygame.error as exc:
            raise DeviceError(f"cannot start the display system: {exc}",
                              hint="is a display attached? headless runs need SDL_VIDEODRIVER=dummy") from None
        n = pygame.display.get_num_displays()
        if not 0 <= int(display) < n:
            pygame.display.quit()
            raise DeviceError(f"projector display {display} does not exist ({n} display(s) found)",
                              hint="set [devices] projector_display to the projector's display number")
        if size is None:
            size = pygame.display.get_desktop_sizes()[int(display)]
        self._size = (int(size[0]), int(size[1]))
        self.settle_s = float(settle_s)
        flags = (pygame.FULLSCREEN | pygame.NOFRAME) if fullscreen else 0
        try:
            self._screen = pygame.display.set_mode(self._size, flags, display=int(display))
        except pygame.error as exc:
            pygame.display.quit()
            raise DeviceError(f"cannot open a {self._size[0]}x{self._size[1]} window on display {display}: "
                              f"{exc}") from None
        actual = tuple(self._screen.get_size())
        if actual != self._size:
            pygame.display.quit()
            raise DeviceError(f"display {display} gave a {actual[0]}x{actual[1]} window instead of "
                              f"{self._size[0]}x{self._size[1]}",
                              hint="set the projector to its native resolution, or leave the size unset")
        pygame.display.set_caption("Leafweave projector")
        pygame.mouse.set_visible(False)
        self._open = True

    @property
    def size(self) -> tuple:
        return self._size

    def show(self, image) -> None:
        if not self._open:
            raise DeviceError("the projector window is closed")
        image = check_projector_image(image, self._size)
        rgb = np.repeat(image[:, :, None], 3, axis=2) if image.ndim == 2 else image
        surface = self._pg.image.frombuffer(np.ascontiguousarray(rgb).tobytes(), self._size, "RGB")
        self._screen.blit(surface, (0, 0))
        self._pg.display.flip()
        self._pg.event.pump()  # keep the window responsive (and the OS from marking it hung)
        if self.settle_s > 0:
            time.sleep(self.settle_s)

    def screen_pixels(self) -> np.ndarray:
        """What the window shows now, ``(height, width, 3)`` uint8 (for tests and diagnostics)."""
        return np.transpose(self._pg.surfarray.array3d(self._screen), (1, 0, 2)).copy()

    def close(self) -> None:
        if self._open:
            self._pg.display.quit()
            self._open = False
