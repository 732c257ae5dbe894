//! Scene flow between consecutive frames (ICP-Flow, Lin & Caesar 2024). Work in progress.
