//! tool (in progress)
