//! maple-train (under construction).
