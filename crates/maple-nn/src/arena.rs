//! Flat parameter arenas: every parameter of a group of networks in one `Vec<f32>`, the matching
//! gradients in a second one of the same length, with named views into both.
//!
//! One flat buffer makes Adam, Polyak averaging, gradient clipping, zeroing and checkpointing
//! single loops, and lets several independent networks (ensemble members, twin critics, target
//! copies) live side by side. Layers hold [`Slot`]s (offset + shape) and read their weights from
//! the arena's `data` and write gradients into its `grad`, so a forward pass borrows `&[f32]` and
//! a backward pass borrows `(&[f32], &mut [f32])` — no interior mutability.

use crate::NnError;

/// A named tensor inside an arena: where it starts and its shape (row-major).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Slot {
    /// First element in the arena.
    pub offset: usize,
    /// Number of elements.
    pub len: usize,
}

impl Slot {
    /// The element range of this slot.
    #[inline]
    pub fn range(&self) -> std::ops::Range<usize> {
        self.offset..self.offset + self.len
    }
    /// This slot's values inside a full arena buffer (`data` or `grad`).
    #[inline]
    pub fn of<'a>(&self, buf: &'a [f32]) -> &'a [f32] {
        &buf[self.range()]
    }
    /// This slot's values inside a full arena buffer, mutably.
    #[inline]
    pub fn of_mut<'a>(&self, buf: &'a mut [f32]) -> &'a mut [f32] {
        &mut buf[self.range()]
    }
}

/// One entry of the arena's table of contents.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Entry {
    /// Unique name, e.g. `"critic1.fc0.weight"`.
    pub name: String,
    /// Row-major shape.
    pub shape: Vec<usize>,
    /// Where the values live.
    pub slot: Slot,
}

/// Parameters and their gradients for a group of networks.
#[derive(Clone, Debug, Default)]
pub struct ParamArena {
    /// All parameter values.
    pub data: Vec<f32>,
    /// Gradients, same layout as `data`.
    pub grad: Vec<f32>,
    entries: Vec<Entry>,
}

impl ParamArena {
    /// An empty arena.
    pub fn new() -> Self {
        Self::default()
    }

    /// Reserves a zero-initialised tensor called `name` with `shape`. Names must be unique.
    pub fn alloc(&mut self, name: impl Into<String>, shape: &[usize]) -> Slot {
        let name = name.into();
        assert!(
            self.entries.iter().all(|e| e.name != name),
            "ParamArena: duplicate parameter name {name}"
        );
        let len: usize = shape.iter().product();
        let slot = Slot { offset: self.data.len(), len };
        self.data.resize(self.data.len() + len, 0.0);
        self.grad.resize(self.grad.len() + len, 0.0);
        self.entries.push(Entry { name, shape: shape.to_vec(), slot });
        slot
    }

    /// Total number of parameters.
    pub fn len(&self) -> usize {
        self.data.len()
    }

    /// Whether the arena holds no parameter.
    pub fn is_empty(&self) -> bool {
        self.data.is_empty()
    }

    /// The table of contents, in allocation order.
    pub fn entries(&self) -> &[Entry] {
        &self.entries
    }

    /// Looks a tensor up by name.
    pub fn entry(&self, name: &str) -> Option<&Entry> {
        self.entries.iter().find(|e| e.name == name)
    }

    /// Sets every gradient to zero.
    pub fn zero_grad(&mut self) {
        self.grad.fill(0.0);
    }

    /// Values of one slot.
    pub fn view(&self, slot: Slot) -> &[f32] {
        slot.of(&self.data)
    }

    /// Values of one slot, mutably.
    pub fn view_mut(&mut self, slot: Slot) -> &mut [f32] {
        slot.of_mut(&mut self.data)
    }

    /// Gradient of one slot.
    pub fn grad_of(&self, slot: Slot) -> &[f32] {
        slot.of(&self.grad)
    }

    /// Borrows values immutably and gradients mutably at the same time (for backward passes).
    pub fn split(&mut self) -> (&[f32], &mut [f32]) {
        (&self.data, &mut self.grad)
    }

    /// Copies every value from `other`, which must have the same table of contents (e.g. a
    /// target network built by the same constructor).
    pub fn copy_values_from(&mut self, other: &ParamArena) -> Result<(), NnError> {
        self.check_same_layout(other)?;
        self.data.copy_from_slice(&other.data);
        Ok(())
    }

    /// Errors unless `other` has exactly the same names, shapes and offsets.
    pub fn check_same_layout(&self, other: &ParamArena) -> Result<(), NnError> {
        if self.entries != other.entries {
            return Err(NnError::Layout(format!(
                "arenas differ: {} tensors / {} values vs {} tensors / {} values",
                self.entries.len(),
                self.len(),
                other.entries.len(),
                other.len()
            )));
        }
        Ok(())
    }
}

/// Returns disjoint mutable views of two slots of one buffer (e.g. a weight and its bias
/// gradient). Panics if they overlap, which would be a construction bug.
pub fn two_mut(buf: &mut [f32], a: Slot, b: Slot) -> (&mut [f32], &mut [f32]) {
    assert!(a.offset + a.len <= b.offset || b.offset + b.len <= a.offset, "overlapping slots");
    if a.offset < b.offset {
        let (lo, hi) = buf.split_at_mut(b.offset);
        (&mut lo[a.range()], &mut hi[..b.len])
    } else {
        let (lo, hi) = buf.split_at_mut(a.offset);
        (&mut hi[..a.len], &mut lo[b.range()])
    }
}

#[cfg(test)]
mod tests;
