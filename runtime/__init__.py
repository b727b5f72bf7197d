"""The multi-camera runtime: detection, fusion, frontalization, virtual view, classification, joints, tracking."""
