"""The add-on's UI: properties, panels, preferences, UI list, overlay and registration (the top
floor: no package below imports it, see docs/ARCHITECTURE.md)."""
