"""A label whose text always fits: cut with an ellipsis where it is too long, the full text
in its tooltip (and still what ``text()`` returns)."""

from __future__ import annotations

from PySide6.QtCore import Qt
from PySide6.QtWidgets import QLabel, QSizePolicy


class ElidedLabel(QLabel):
    """A one-line :class:`QLabel` that elides its text to its width (``…`` at the
    ``mode`` end) instead of widening its layout or being cut mid-letter; the full text is
    the tooltip unless another tooltip is set."""

    def __init__(self, text: str = "", parent=None, mode=Qt.TextElideMode.ElideRight):
        super().__init__(parent)
        self._full = ""
        self._mode = mode
        self._own_tip = False
        self.setSizePolicy(QSizePolicy.Policy.Ignored, QSizePolicy.Policy.Fixed)
        self.setText(text)

    def setText(self, text: str) -> None:  # noqa: N802
        self._full = str(text)
        if not self._own_tip:
            super().setToolTip(self._full)
        self._elide()

    def text(self) -> str:
        return self._full

    def shown(self) -> str:
        """The text as drawn (elided)."""
        return super().text()

    def setToolTip(self, tip: str) -> None:  # noqa: N802
        self._own_tip = bool(tip)
        super().setToolTip(tip or self._full)

    def resizeEvent(self, event) -> None:  # noqa: N802
        super().resizeEvent(event)
        self._elide()

    def _elide(self) -> None:
        width = max(self.width() - 2, 0)
        shown = self.fontMetrics().elidedText(self._full, self._mode, width) if width else ""
        super().setText(shown if width else self._full)
