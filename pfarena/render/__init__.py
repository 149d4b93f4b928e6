"""Renderers: functions of a snapshot. Frames use Pillow; figures use matplotlib, imported lazily."""
