//! maple-agents (under construction).
