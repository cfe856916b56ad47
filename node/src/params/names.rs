//! ROS 2 name resolution: namespaces, fully qualified node names, `~/x`, relative and
//! absolute topic names.

pub(super) fn normalise_namespace(ns: &str) -> String {
    let trimmed = ns.trim_matches('/');
    if trimmed.is_empty() {
        "/".to_owned()
    } else {
        format!("/{trimmed}")
    }
}

pub(super) fn fully_qualified(namespace: &str, name: &str) -> String {
    if namespace == "/" {
        format!("/{name}")
    } else {
        format!("{namespace}/{name}")
    }
}

/// `~/x` -> `/ns/node/x`, `x` -> `/ns/x`, `/x` -> `/x`.
pub fn resolve_name(name: &str, namespace: &str, node: &str) -> String {
    let ns = normalise_namespace(namespace);
    let join = |base: &str, rest: &str| {
        let rest = rest.trim_start_matches('/');
        if base == "/" {
            format!("/{rest}")
        } else {
            format!("{base}/{rest}")
        }
    };
    if name == "~" {
        fully_qualified(&ns, node)
    } else if let Some(rest) = name.strip_prefix("~/") {
        join(&fully_qualified(&ns, node), rest)
    } else if name.starts_with('/') {
        name.to_owned()
    } else {
        join(&ns, name)
    }
}
