//! Multi-object tracking (AB3DMOT / ImmortalTracker style). Work in progress.
