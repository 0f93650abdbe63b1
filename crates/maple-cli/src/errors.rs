//! How the binary prints an error: its message, then each cause that adds information. A cause
//! whose text is already contained in what was printed (a library error that repeats its
//! source's message, an I/O error restated in context) is left out, so each fact appears once.

/// The lines printed for `e`: `error: …`, then `  caused by: …` for each cause not already said.
pub fn render(e: &anyhow::Error) -> String {
    let mut said: Vec<String> = Vec::new();
    let mut out = String::new();
    for (i, cause) in e.chain().enumerate() {
        let text = cause.to_string();
        if i > 0 && said.iter().any(|s| s.contains(text.trim())) {
            continue;
        }
        out.push_str(if i == 0 { "error: " } else { "  caused by: " });
        out.push_str(&text);
        out.push('\n');
        said.push(text);
    }
    out
}

#[cfg(test)]
mod tests;
