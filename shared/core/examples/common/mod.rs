//! What the measurement examples share: their command-line flags.

/// The example's arguments; flags are taken out as they are read, the rest stays.
pub struct Args(pub Vec<String>);

impl Args {
    pub fn from_env() -> Self {
        Self(std::env::args().skip(1).collect())
    }

    /// The value after `flag` (both removed), if `flag` was given.
    pub fn value(&mut self, flag: &str) -> Option<String> {
        let i = self.0.iter().position(|a| a == flag)?;
        let v = self.0.get(i + 1).cloned();
        self.0.drain(i..(i + 2).min(self.0.len()));
        v
    }

    /// Whether the switch `flag` was given (removed).
    pub fn switch(&mut self, flag: &str) -> bool {
        self.0.iter().position(|a| a == flag).map(|i| self.0.remove(i)).is_some()
    }
}
