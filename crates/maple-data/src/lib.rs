//! maple-data (under construction).
