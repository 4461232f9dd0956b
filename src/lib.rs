//! semgrid: the command-line side of the stack. File formats, owned mappers, renderings and
//! the synthetic SemanticKITTI generator; the grid computation itself lives in `gridcore`.

pub mod accuracy;
pub mod io;
pub mod mapper;
pub mod render;
pub mod simulate;
