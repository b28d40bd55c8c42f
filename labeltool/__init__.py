"""Expert wingtip labelling tool in the browser (SPEC §5, §9).

An expert opens a rendered dataset and marks the intruder's two wingtips on each frame to a fraction
of a pixel, without being shown the ground truth. The server (:mod:`labeltool.server`) is the Python
standard library's ``ThreadingHTTPServer`` bound to 127.0.0.1; the page is plain HTML/CSS/JS under
``labeltool/static`` (no build step, no CDN). Labels live beside the rendered data in
``<dataset>/labels/<annotator>.csv`` (:mod:`labeltool.store`), written atomically after every change.
:mod:`labeltool.report` exports COCO keypoints and reports annotator error and agreement.
"""

__all__ = ["cli", "data", "report", "server", "store"]
