//! Regenerates `docs/grid_conventions.png`, the README's picture of the grid conventions.
fn main() -> anyhow::Result<()> {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("docs/grid_conventions.png");
    semgrid::render::write_conventions_png(&path)?;
    println!("wrote {}", path.display());
    Ok(())
}
