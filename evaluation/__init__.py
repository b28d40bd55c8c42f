"""Evaluation library: the thesis' algorithms and studies (numpy / OpenCV / scikit-image / pycolmap).

Never imports bpy. Sub-packages: ``direction`` (wingtips and relative direction angle, thesis 1),
``rotation`` (camera rotation solvers, thesis 2), ``tracking`` (intruder EKF and collision risk).
"""
