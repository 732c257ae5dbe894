//! Tracking metrics (CLEAR MOT) for the vehicle class. Work in progress.
