//! What one evaluation may spend: the budget a derivation, or the evaluation of a file's
//! attribute defaults, runs under.
//!
//! Two quantities are bounded, both checked where they grow, so a runaway rule stops with a
//! located error long before it exhausts the machine:
//!
//! - **work**: one unit per expression evaluated, per element of a large array and per 32 bytes
//!   of a large string made, and per operation plus one per vertex of the geometry it works on
//!   (each is some tens of nanoseconds). It bounds time: a rule that makes a million-item array
//!   on each of 100,000 shapes stops after seconds, not hours.
//! - **bytes of values alive**: every string, array, attribute table and geometry of at least
//!   [`TRACKED_BYTES`] is registered when it is made, as a weak reference with its size; smaller
//!   ones are counted with the pending task that holds them. The registry is swept (dead
//!   entries dropped, the sum recounted) only when the running sum crosses the limit, so the
//!   cost is amortised over the bytes made. A value shared by many shapes counts once.
//!
//! Values made before the derivation (the rule set's defaults, parameter values) are shared and
//! were bounded when they were made; they are not counted again.

use super::ast::Span;
use super::diag::Diag;
use super::geom::Geometry;
use super::{Array, Limits, Value};
use std::cell::{Cell, RefCell};
use std::rc::{self, Rc};
use std::sync::{self, Arc};

/// Values and geometry of at least this many bytes are registered one by one; smaller ones are
/// counted where they are held (a pending task's arguments).
pub const TRACKED_BYTES: usize = 1024;

/// Bytes of a made string (and of an array's small strings) per work unit.
const BYTES_PER_UNIT: usize = 32;

/// A weak reference to something registered, to tell whether it is still alive.
enum Handle {
    Str(sync::Weak<str>),
    Array(sync::Weak<Array>),
    Attrs(rc::Weak<Vec<Value>>),
    Geometry(rc::Weak<Geometry>),
}

impl Handle {
    fn alive(&self) -> bool {
        match self {
            Handle::Str(w) => w.strong_count() > 0,
            Handle::Array(w) => w.strong_count() > 0,
            Handle::Attrs(w) => w.strong_count() > 0,
            Handle::Geometry(w) => w.strong_count() > 0,
        }
    }
}

#[derive(Default)]
struct Held {
    registered: Vec<(Handle, usize)>,
    /// Bytes of the registered entries, dead ones included until the next sweep.
    registered_bytes: usize,
    /// Bytes of pending tasks (their own size and their small arguments).
    pending_bytes: usize,
}

/// Which budget ran out.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Exceeded {
    Work { limit: u64 },
    Bytes { limit: usize, held: usize },
}

impl Exceeded {
    /// The located error for an overrun noticed at `span`.
    pub fn at(self, span: &Span) -> Diag {
        match self {
            Exceeded::Work { limit } => Diag::new(
                format!("the derivation exceeds its work budget of {limit} units (grammar::Limits::max_work)"),
                span.clone(),
            )
            .note("each expression evaluated, array element made, 32 bytes of string made and vertex an operation works on is one unit")
            .note("a rule or function repeats costly work without bound"),
            Exceeded::Bytes { limit, held } => Diag::new(
                format!(
                    "the derivation holds {held} bytes of values and geometry alive, above its budget of {limit} \
                     bytes (grammar::Limits::max_value_bytes)"
                ),
                span.clone(),
            )
            .note("large strings, arrays or geometry are kept by many pending shapes"),
        }
    }
}

/// The work done and the bytes held by one evaluation, against the limits it runs under.
pub struct Budget {
    max_work: u64,
    max_bytes: usize,
    work: Cell<u64>,
    held: RefCell<Held>,
}

impl Budget {
    pub fn new(limits: &Limits) -> Self {
        Budget {
            max_work: limits.max_work,
            max_bytes: limits.max_value_bytes,
            work: Cell::new(0),
            held: RefCell::new(Held::default()),
        }
    }

    /// Work units spent so far.
    pub fn work(&self) -> u64 {
        self.work.get()
    }

    /// Spends `units` of work.
    #[inline]
    pub fn spend(&self, units: u64) -> Result<(), Exceeded> {
        let work = self.work.get().saturating_add(units);
        self.work.set(work);
        if work > self.max_work {
            return Err(Exceeded::Work { limit: self.max_work });
        }
        Ok(())
    }

    /// Counts `v` if it was just made (no other reference holds it and it is not registered
    /// yet): a large string or array is registered and its making paid for in work.
    #[inline]
    pub fn made(&self, v: &Value) -> Result<(), Exceeded> {
        match v {
            // Every expression's value passes here; numbers and booleans cost nothing.
            Value::Str(_) | Value::Array(_) => self.made_shared(v),
            Value::Num(_) | Value::Bool(_) => Ok(()),
        }
    }

    fn made_shared(&self, v: &Value) -> Result<(), Exceeded> {
        let (handle, items) = match v {
            Value::Str(s) if Arc::strong_count(s) == 1 && Arc::weak_count(s) == 0 => {
                (Handle::Str(Arc::downgrade(s)), 0)
            }
            Value::Array(a) if Arc::strong_count(a) == 1 && Arc::weak_count(a) == 0 => {
                (Handle::Array(Arc::downgrade(a)), a.items.len())
            }
            _ => return Ok(()),
        };
        let bytes = payload_bytes(v);
        if bytes < TRACKED_BYTES {
            return Ok(());
        }
        self.spend((items + bytes / BYTES_PER_UNIT) as u64)?;
        self.register(handle, bytes)
    }

    /// Registers a table of attribute values a shape has just made its own (`set`).
    pub fn made_attrs(&self, attrs: &Rc<Vec<Value>>) -> Result<(), Exceeded> {
        self.made_rc(attrs, |a| slots_bytes(a), Handle::Attrs)
    }

    /// Registers geometry an operation has just made.
    pub fn made_geometry(&self, g: &Rc<Geometry>) -> Result<(), Exceeded> {
        self.made_rc(g, geometry_bytes, Handle::Geometry)
    }

    /// Registers `rc` if it was just made (held once, not registered yet) and is large.
    fn made_rc<T>(
        &self,
        rc: &Rc<T>,
        bytes: impl Fn(&T) -> usize,
        handle: fn(rc::Weak<T>) -> Handle,
    ) -> Result<(), Exceeded> {
        if Rc::strong_count(rc) != 1 || Rc::weak_count(rc) != 0 {
            return Ok(());
        }
        let bytes = bytes(rc);
        if bytes < TRACKED_BYTES {
            return Ok(());
        }
        self.register(handle(Rc::downgrade(rc)), bytes)
    }

    /// Counts a pending task of `bytes` (see [`task_bytes`]).
    pub fn push_pending(&self, bytes: usize) -> Result<(), Exceeded> {
        let mut held = self.held.borrow_mut();
        held.pending_bytes += bytes;
        self.settle(&mut held)
    }

    /// Releases a pending task counted by [`Budget::push_pending`].
    pub fn pop_pending(&self, bytes: usize) {
        let mut held = self.held.borrow_mut();
        held.pending_bytes = held.pending_bytes.saturating_sub(bytes);
    }

    fn register(&self, handle: Handle, bytes: usize) -> Result<(), Exceeded> {
        let mut held = self.held.borrow_mut();
        held.registered.push((handle, bytes));
        held.registered_bytes += bytes;
        self.settle(&mut held)
    }

    /// Within the limit, or swept and still above it.
    fn settle(&self, held: &mut Held) -> Result<(), Exceeded> {
        if held.registered_bytes + held.pending_bytes <= self.max_bytes {
            return Ok(());
        }
        held.registered.retain(|(h, _)| h.alive());
        held.registered_bytes = held.registered.iter().map(|(_, b)| b).sum();
        let total = held.registered_bytes + held.pending_bytes;
        if total > self.max_bytes {
            return Err(Exceeded::Bytes { limit: self.max_bytes, held: total });
        }
        Ok(())
    }
}

/// Bytes of the payloads of `values` that are not registered on their own (small strings and
/// arrays), plus the slots themselves.
fn slots_bytes(values: &[Value]) -> usize {
    values
        .iter()
        .map(|v| {
            let payload = payload_bytes(v);
            std::mem::size_of::<Value>() + if payload < TRACKED_BYTES { payload } else { 0 }
        })
        .sum()
}

/// Bytes a value holds beyond its slot: a string's text, an array's slots and small strings.
fn payload_bytes(v: &Value) -> usize {
    match v {
        Value::Str(s) => s.len(),
        Value::Array(a) => slots_bytes(&a.items),
        Value::Num(_) | Value::Bool(_) => 0,
    }
}

fn geometry_bytes(g: &Geometry) -> usize {
    g.polys.iter().map(|p| std::mem::size_of_val(p) + std::mem::size_of_val(p.as_slice())).sum()
}

/// What a pending task of `task_size` bytes with arguments `args` holds that is not registered
/// elsewhere.
pub fn task_bytes(task_size: usize, args: &[Value]) -> usize {
    task_size + slots_bytes(args)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn limits(max_work: u64, max_value_bytes: usize) -> Limits {
        Limits { max_work, max_value_bytes, ..Limits::default() }
    }

    fn big_array(items: usize) -> Value {
        Value::Array(Arc::new(Array {
            elem: super::super::ElemType::Num,
            items: vec![Value::Num(1.0); items],
            cols: None,
        }))
    }

    #[test]
    fn work_runs_out_at_its_limit() {
        let b = Budget::new(&limits(10, usize::MAX));
        assert_eq!(b.spend(10), Ok(()));
        assert_eq!(b.spend(1), Err(Exceeded::Work { limit: 10 }));
    }

    #[test]
    fn values_alive_count_and_dead_ones_are_swept() {
        let per = 1000 * std::mem::size_of::<Value>();
        let b = Budget::new(&limits(u64::MAX, 3 * per));
        let kept: Vec<Value> = (0..3).map(|_| big_array(1000)).collect();
        for v in &kept {
            assert_eq!(b.made(v), Ok(()));
        }
        // A fourth while three are alive is over the limit...
        let fourth = big_array(1000);
        assert_eq!(b.made(&fourth), Err(Exceeded::Bytes { limit: 3 * per, held: 4 * per }));
        // ...but made after one of them died it fits: the sweep finds the dead one.
        drop(fourth);
        drop(kept);
        for _ in 0..100 {
            let v = big_array(1000);
            assert_eq!(b.made(&v), Ok(()));
        }
    }

    #[test]
    fn a_shared_or_registered_value_counts_once() {
        let per = 1000 * std::mem::size_of::<Value>();
        let b = Budget::new(&limits(u64::MAX, per));
        let v = big_array(1000);
        assert_eq!(b.made(&v), Ok(()));
        assert_eq!(b.made(&v), Ok(()), "registered already");
        let shared = v.clone();
        assert_eq!(b.made(&shared), Ok(()), "a clone is no new value");
    }

    #[test]
    fn small_values_are_counted_with_their_task() {
        let args = vec![Value::Str(Arc::from("abc")), Value::Num(1.0)];
        assert_eq!(task_bytes(100, &args), 100 + 2 * std::mem::size_of::<Value>() + 3);
        let b = Budget::new(&limits(u64::MAX, 150));
        assert_eq!(b.push_pending(100), Ok(()));
        assert!(b.push_pending(100).is_err());
        b.pop_pending(100);
        b.pop_pending(100);
        assert_eq!(b.push_pending(150), Ok(()));
    }
}
