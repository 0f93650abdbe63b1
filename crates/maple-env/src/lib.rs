//! maple-env (under construction).
