//! The experiment pages: `plot` (curves and tables from run directories), `report`
//! (docs/results.md from the committed results, with `results` reading them) and `theory`
//! (the paper's theorems on finite MDPs).

#[cfg(test)]
mod committed_csv;
pub mod plot;
pub mod report;
pub mod results;
pub mod theory;
