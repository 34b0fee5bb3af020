//! Simulated L1/L2/L3 byte arrays.

use frontnet_ir::plan::Level;

/// The three memories.
pub struct Memories {
    pub l1: Vec<u8>,
    pub l2: Vec<u8>,
    pub l3: Vec<u8>,
}

impl Memories {
    pub fn level(&self, l: Level) -> &[u8] {
        match l {
            Level::L1 => &self.l1,
            Level::L2 => &self.l2,
            Level::L3 => &self.l3,
        }
    }

    pub fn level_mut(&mut self, l: Level) -> &mut Vec<u8> {
        match l {
            Level::L1 => &mut self.l1,
            Level::L2 => &mut self.l2,
            Level::L3 => &mut self.l3,
        }
    }
}
