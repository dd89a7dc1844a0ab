"""Embedded default data and the demo job: scene builders (characters.py and
the modules it re-exports: body_*.py, face_pair.py, bpy_helpers.py), the ICT FaceKit
subset (data/ict_faces.npz, made by make_ict_subset.py) and run_demo.py."""
