//! Typed errors. Every variant carries the context a user needs to find the problem:
//! the file, the node and op, the tensor, the shape or limit involved.

use std::fmt;

#[derive(Debug)]
pub enum Error {
    /// No usable Vulkan adapter (or none matching `DEPTHC_ADAPTER`).
    NoAdapter(String),
    /// The adapter refused the device, or a GPU operation failed.
    Gpu(String),
    /// A model file could not be read or is malformed (not a graph problem).
    ModelFile { path: String, msg: String },
    /// The graph is invalid: unknown op, bad attribute, dangling edge, cycle, bad parameter...
    Graph {
        node: Option<String>,
        tensor: Option<String>,
        msg: String,
    },
    /// A shape rule failed when a session was created for given input shapes.
    Shape {
        node: String,
        op: String,
        msg: String,
    },
    /// An input given to a session or run is missing, of the wrong size or dtype.
    Input { name: String, msg: String },
    /// A size exceeds a device limit.
    Limit {
        what: String,
        needed: u64,
        limit: u64,
    },
    /// Reading or writing a file failed.
    Io { path: String, msg: String },
    /// The GPU did not finish within the timeout.
    Timeout { seconds: f64 },
}

pub type Result<T> = std::result::Result<T, Error>;

impl Error {
    pub fn graph(node: impl Into<String>, msg: impl Into<String>) -> Self {
        Error::Graph {
            node: Some(node.into()),
            tensor: None,
            msg: msg.into(),
        }
    }
    pub fn graph_tensor(
        node: Option<&str>,
        tensor: impl Into<String>,
        msg: impl Into<String>,
    ) -> Self {
        Error::Graph {
            node: node.map(str::to_string),
            tensor: Some(tensor.into()),
            msg: msg.into(),
        }
    }
    pub fn input(name: impl Into<String>, msg: impl Into<String>) -> Self {
        Error::Input {
            name: name.into(),
            msg: msg.into(),
        }
    }
    pub fn io(path: impl AsRef<std::path::Path>, e: impl fmt::Display) -> Self {
        Error::Io {
            path: path.as_ref().display().to_string(),
            msg: e.to_string(),
        }
    }
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Error::NoAdapter(msg) => write!(f, "no GPU adapter: {msg}"),
            Error::Gpu(msg) => write!(f, "GPU error: {msg}"),
            Error::ModelFile { path, msg } => write!(f, "model file {path}: {msg}"),
            Error::Graph { node, tensor, msg } => {
                write!(f, "invalid graph")?;
                if let Some(n) = node {
                    write!(f, ": node '{n}'")?;
                }
                if let Some(t) = tensor {
                    write!(f, ", tensor '{t}'")?;
                }
                write!(f, ": {msg}")
            }
            Error::Shape { node, op, msg } => write!(f, "{op} node '{node}': {msg}"),
            Error::Input { name, msg } => write!(f, "input '{name}': {msg}"),
            Error::Limit {
                what,
                needed,
                limit,
            } => {
                write!(
                    f,
                    "{what} needs {needed} bytes, over the device limit of {limit} bytes"
                )
            }
            Error::Io { path, msg } => write!(f, "{path}: {msg}"),
            Error::Timeout { seconds } => {
                write!(f, "GPU work did not finish within {seconds:.0} s")
            }
        }
    }
}

impl std::error::Error for Error {}
