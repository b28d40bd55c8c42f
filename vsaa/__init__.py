"""vsaa: the pure-Python world model (conventions, cameras, flight paths, scenarios) and the CLI.

Never imports bpy; the renderer (package ``render``) and the evaluation (package ``evaluation``)
both build on it.
"""

__version__ = "0.1.0"
