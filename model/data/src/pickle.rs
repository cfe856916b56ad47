//! A small Python pickle reader (protocols 0 to 5) and writer, in Rust, without Python.
//!
//! It decodes the data a CARLA recording script puts in `meta.pkl`: dicts, lists, tuples,
//! numbers, strings, bytes, and numpy arrays pickled by numpy 1.x or 2.x
//! (`numpy.core.multiarray._reconstruct` / `numpy._core.multiarray._reconstruct` with a
//! `numpy.dtype` and a BUILD state, protocol 5's `_frombuffer` with an in-band
//! `bytearray8`/bytes buffer, numpy scalars). Nothing is imported or executed: any other
//! class comes back as [`Value::Object`] holding its name, arguments and state.
//! Out-of-band buffers (protocol 5 `NEXT_BUFFER`) are rejected, as there is no side channel.
//!
//! [`to_bytes`] writes the same kinds of values (numpy arrays as protocol-2-style
//! `_reconstruct` pickles that numpy 1.x and 2.x both load), used by the generator.

use std::cell::RefCell;
use std::collections::HashMap;
use std::rc::Rc;

/// A decoded pickle value. Containers hold their items in pickle order.
#[derive(Debug, Clone, PartialEq)]
pub enum Value {
    None,
    Bool(bool),
    Int(i64),
    Float(f64),
    Str(String),
    /// `bytes` and `bytearray`.
    Bytes(Vec<u8>),
    List(Vec<Value>),
    Tuple(Vec<Value>),
    /// A dict as key/value pairs in insertion order.
    Dict(Vec<(Value, Value)>),
    /// `set` and `frozenset`.
    Set(Vec<Value>),
    /// A numpy array or numpy scalar array, converted to f64 in C order.
    Array(NdArray),
    /// A reference to a class or function that was never called.
    Global {
        module: String,
        name: String,
    },
    /// An object of a class this reader does not interpret.
    Object {
        module: String,
        name: String,
        args: Box<Value>,
        state: Option<Box<Value>>,
    },
}

/// The element type of a numpy array (`dtype.kind` and `dtype.itemsize`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DType {
    /// numpy kind: `'f'` float, `'i'` signed, `'u'` unsigned, `'b'` bool.
    pub kind: char,
    /// Bytes per element.
    pub itemsize: usize,
    /// Byte order of the pickled data.
    pub big_endian: bool,
}

/// A numpy array: shape, element type as pickled, and the values as f64 in C (row-major) order.
#[derive(Debug, Clone, PartialEq)]
pub struct NdArray {
    pub dtype: DType,
    pub shape: Vec<usize>,
    pub data: Vec<f64>,
}

/// What went wrong while reading a pickle, with the byte offset where it happened.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum PickleError {
    #[error("pickle ends early at byte {0}")]
    Truncated(usize),
    #[error("unsupported pickle opcode 0x{opcode:02x} at byte {offset}")]
    UnknownOpcode { opcode: u8, offset: usize },
    #[error("unsupported pickle protocol {0}")]
    Protocol(u8),
    #[error("malformed pickle at byte {offset}: {what}")]
    Malformed { offset: usize, what: String },
    #[error("numpy array in pickle: {0}")]
    Numpy(String),
    #[error("pickle nests deeper than {0} levels")]
    TooDeep(usize),
    #[error("pickle expands to too many values (shared references repeated over and over)")]
    TooLarge,
}

/// Intermediate objects: containers are shared so that memoised references see later appends
/// (pickle memoises an empty list, then fills it) and BUILD on a memoised dtype.
#[derive(Debug, Clone)]
enum Obj {
    None,
    Bool(bool),
    Int(i64),
    Float(f64),
    Str(Rc<str>),
    Bytes(Rc<Vec<u8>>),
    List(Rc<RefCell<Vec<Obj>>>),
    Tuple(Rc<Vec<Obj>>),
    Dict(Rc<RefCell<Vec<(Obj, Obj)>>>),
    Set(Rc<RefCell<Vec<Obj>>>),
    Global(Rc<(String, String)>),
    Instance(Rc<RefCell<Instance>>),
}

#[derive(Debug)]
struct Instance {
    module: String,
    name: String,
    args: Obj,
    state: Option<Obj>,
}

const MAX_DEPTH: usize = 256;

/// Decodes one pickle.
pub fn from_bytes(data: &[u8]) -> Result<Value, PickleError> {
    Machine::new(data).decode()
}

/// The values (nodes, array elements, string and bytes lengths) a decoded pickle may hold
/// at least, and per input byte beyond that.
const MIN_BUDGET: usize = 1 << 20;
const BUDGET_PER_BYTE: usize = 4;

fn spend(budget: &std::cell::Cell<usize>, n: usize) -> Result<(), PickleError> {
    let left = budget.get();
    if n > left {
        return Err(PickleError::TooLarge);
    }
    budget.set(left - n);
    Ok(())
}

struct Machine<'a> {
    data: &'a [u8],
    pos: usize,
    stack: Vec<Obj>,
    marks: Vec<usize>,
    memo: HashMap<u32, Obj>,
}

/// What is left on the stack and in the memo (the decoded root included, see
/// [`Machine::decode`]) is freed through [`break_cycles`].
impl Drop for Machine<'_> {
    fn drop(&mut self) {
        let memo = std::mem::take(&mut self.memo).into_values();
        break_cycles(self.stack.drain(..).chain(memo));
    }
}

/// Empties every container reachable from `roots`. Memo references and DUP can make a
/// container hold itself (`x = []; x.append(x)`): a cycle of `Rc`s that is never freed,
/// one leak per such pickle in a process that reads many (found by the `carla` fuzz
/// target). Each object is visited once, so shared tuples cost no more than their count.
fn break_cycles(roots: impl IntoIterator<Item = Obj>) {
    let mut seen = std::collections::HashSet::new();
    let mut todo: Vec<Obj> = roots.into_iter().collect();
    while let Some(obj) = todo.pop() {
        let key = match &obj {
            Obj::List(l) | Obj::Set(l) => Rc::as_ptr(l) as *const (),
            Obj::Dict(d) => Rc::as_ptr(d) as *const (),
            Obj::Tuple(t) => Rc::as_ptr(t) as *const (),
            Obj::Instance(inst) => Rc::as_ptr(inst) as *const (),
            _ => continue,
        };
        if !seen.insert(key) {
            continue;
        }
        match obj {
            Obj::List(l) | Obj::Set(l) => todo.append(&mut l.borrow_mut()),
            Obj::Dict(d) => {
                for (k, v) in std::mem::take(&mut *d.borrow_mut()) {
                    todo.push(k);
                    todo.push(v);
                }
            }
            Obj::Tuple(t) => todo.extend(t.iter().cloned()),
            Obj::Instance(inst) => {
                let mut inst = inst.borrow_mut();
                todo.push(std::mem::replace(&mut inst.args, Obj::None));
                todo.extend(inst.state.take());
            }
            _ => {}
        }
    }
}

impl<'a> Machine<'a> {
    fn new(data: &'a [u8]) -> Self {
        Machine {
            data,
            pos: 0,
            stack: Vec::new(),
            marks: Vec::new(),
            memo: HashMap::new(),
        }
    }

    fn malformed(&self, what: impl Into<String>) -> PickleError {
        PickleError::Malformed {
            offset: self.pos,
            what: what.into(),
        }
    }

    fn take(&mut self, n: usize) -> Result<&'a [u8], PickleError> {
        if n > self.data.len() - self.pos {
            return Err(PickleError::Truncated(self.data.len()));
        }
        let s = &self.data[self.pos..self.pos + n];
        self.pos += n;
        Ok(s)
    }

    fn u8(&mut self) -> Result<u8, PickleError> {
        Ok(self.take(1)?[0])
    }
    fn u16(&mut self) -> Result<u16, PickleError> {
        Ok(u16::from_le_bytes(self.take(2)?.try_into().unwrap()))
    }
    fn u32(&mut self) -> Result<u32, PickleError> {
        Ok(u32::from_le_bytes(self.take(4)?.try_into().unwrap()))
    }
    fn u64(&mut self) -> Result<u64, PickleError> {
        Ok(u64::from_le_bytes(self.take(8)?.try_into().unwrap()))
    }
    fn len64(&mut self) -> Result<usize, PickleError> {
        let n = self.u64()?;
        usize::try_from(n).map_err(|_| PickleError::Truncated(self.data.len()))
    }

    /// A text line without its trailing newline (protocol 0 opcodes).
    fn line(&mut self) -> Result<&'a str, PickleError> {
        let rest = &self.data[self.pos..];
        let end = rest
            .iter()
            .position(|&b| b == b'\n')
            .ok_or(PickleError::Truncated(self.data.len()))?;
        self.pos += end + 1;
        std::str::from_utf8(&rest[..end]).map_err(|_| self.malformed("text line is not UTF-8"))
    }

    fn utf8(&self, bytes: &[u8]) -> Result<Obj, PickleError> {
        std::str::from_utf8(bytes)
            .map(|s| Obj::Str(s.into()))
            .map_err(|_| self.malformed("string is not UTF-8"))
    }

    fn pop(&mut self) -> Result<Obj, PickleError> {
        self.stack
            .pop()
            .ok_or_else(|| self.malformed("stack underflow"))
    }

    fn top(&self) -> Result<&Obj, PickleError> {
        self.stack
            .last()
            .ok_or_else(|| self.malformed("stack underflow"))
    }

    fn pop_mark(&mut self) -> Result<Vec<Obj>, PickleError> {
        let mark = self
            .marks
            .pop()
            .ok_or_else(|| self.malformed("no MARK on the stack"))?;
        if mark > self.stack.len() {
            return Err(self.malformed("MARK above the stack"));
        }
        Ok(self.stack.split_off(mark))
    }

    fn memo_get(&self, key: u32) -> Result<Obj, PickleError> {
        self.memo
            .get(&key)
            .cloned()
            .ok_or_else(|| self.malformed(format!("memo key {key} not set")))
    }

    fn memo_put(&mut self, key: u32) -> Result<(), PickleError> {
        let top = self.top()?.clone();
        self.memo.insert(key, top);
        Ok(())
    }

    fn push_items_to(&mut self, target: &Obj, items: Vec<Obj>) -> Result<(), PickleError> {
        match target {
            Obj::List(l) => l.borrow_mut().extend(items),
            Obj::Set(s) => s.borrow_mut().extend(items),
            _ => return Err(self.malformed("APPEND to something that is not a list")),
        }
        Ok(())
    }

    fn set_items(&mut self, target: &Obj, items: Vec<Obj>) -> Result<(), PickleError> {
        if !items.len().is_multiple_of(2) {
            return Err(self.malformed("SETITEMS with an odd number of items"));
        }
        let Obj::Dict(d) = target else {
            return Err(self.malformed("SETITEM on something that is not a dict"));
        };
        let mut d = d.borrow_mut();
        let mut it = items.into_iter();
        while let (Some(k), Some(v)) = (it.next(), it.next()) {
            d.push((k, v));
        }
        Ok(())
    }

    /// Runs the pickle and copies its result out.
    fn decode(&mut self) -> Result<Value, PickleError> {
        let root = self.run()?;
        // Memo references (`BINGET`) share objects, which the decoded tree copies: a few
        // bytes of nested references can stand for 2^40 values. A pickle that is not shared
        // decodes to at most about one value per input byte, so the budget is generous for
        // real files.
        let budget = std::cell::Cell::new(MIN_BUDGET + BUDGET_PER_BYTE * self.data.len());
        let value = freeze(&root, 0, &budget);
        // Back on the stack, the root is freed with the rest when the machine drops.
        self.stack.push(root);
        value
    }

    fn run(&mut self) -> Result<Obj, PickleError> {
        loop {
            let offset = self.pos;
            let op = self.u8()?;
            match op {
                0x80 => {
                    let proto = self.u8()?;
                    if proto > 5 {
                        return Err(PickleError::Protocol(proto));
                    }
                }
                0x95 => {
                    self.u64()?; // FRAME: a length hint only
                }
                b'.' => return self.pop(),
                b'(' => self.marks.push(self.stack.len()),
                b'0' => {
                    self.pop()?;
                }
                b'1' => {
                    self.pop_mark()?;
                }
                b'2' => {
                    let t = self.top()?.clone();
                    self.stack.push(t);
                }
                b'N' => self.stack.push(Obj::None),
                0x88 => self.stack.push(Obj::Bool(true)),
                0x89 => self.stack.push(Obj::Bool(false)),
                b'I' => {
                    let line = self.line()?;
                    let v = match line {
                        "00" => Obj::Bool(false),
                        "01" => Obj::Bool(true),
                        _ => Obj::Int(line.trim().parse().map_err(|_| self.malformed("bad INT"))?),
                    };
                    self.stack.push(v);
                }
                b'L' => {
                    let line = self.line()?.trim_end_matches('L');
                    let v = line
                        .parse()
                        .map_err(|_| self.malformed("LONG too large or malformed"))?;
                    self.stack.push(Obj::Int(v));
                }
                b'J' => {
                    let v = i32::from_le_bytes(self.take(4)?.try_into().unwrap());
                    self.stack.push(Obj::Int(v as i64));
                }
                b'K' => {
                    let v = self.u8()?;
                    self.stack.push(Obj::Int(v as i64));
                }
                b'M' => {
                    let v = self.u16()?;
                    self.stack.push(Obj::Int(v as i64));
                }
                0x8a | 0x8b => {
                    let n = if op == 0x8a {
                        self.u8()? as usize
                    } else {
                        self.u32()? as usize
                    };
                    let bytes = self.take(n)?;
                    let v = long_from_le(bytes)
                        .ok_or_else(|| self.malformed("integer wider than 64 bits"))?;
                    self.stack.push(Obj::Int(v));
                }
                b'F' => {
                    let v = self
                        .line()?
                        .trim()
                        .parse()
                        .map_err(|_| self.malformed("bad FLOAT"))?;
                    self.stack.push(Obj::Float(v));
                }
                b'G' => {
                    let v = f64::from_be_bytes(self.take(8)?.try_into().unwrap());
                    self.stack.push(Obj::Float(v));
                }
                b'S' => {
                    let line = self.line()?;
                    let v =
                        unquote_python2_string(line).ok_or_else(|| self.malformed("bad STRING"))?;
                    self.stack.push(Obj::Bytes(Rc::new(v)));
                }
                b'T' | b'U' => {
                    // Python 2 str: raw bytes (Python 3 loads them as str with an encoding;
                    // keep them as bytes, which numpy's raw data needs).
                    let n = if op == b'T' {
                        self.u32()? as usize
                    } else {
                        self.u8()? as usize
                    };
                    let v = self.take(n)?.to_vec();
                    self.stack.push(Obj::Bytes(Rc::new(v)));
                }
                b'V' => {
                    let line = self.line()?;
                    self.stack.push(Obj::Str(line.into()));
                }
                b'X' | 0x8c | 0x8d => {
                    let n = match op {
                        b'X' => self.u32()? as usize,
                        0x8c => self.u8()? as usize,
                        _ => self.len64()?,
                    };
                    let bytes = self.take(n)?;
                    let v = self.utf8(bytes)?;
                    self.stack.push(v);
                }
                b'B' | b'C' | 0x8e | 0x96 => {
                    let n = match op {
                        b'B' => self.u32()? as usize,
                        b'C' => self.u8()? as usize,
                        _ => self.len64()?,
                    };
                    let v = self.take(n)?.to_vec();
                    self.stack.push(Obj::Bytes(Rc::new(v)));
                }
                0x97 | 0x98 => {
                    return Err(self.malformed(
                        "out-of-band buffers (protocol 5 NEXT_BUFFER) are not supported",
                    ))
                }
                b']' => self
                    .stack
                    .push(Obj::List(Rc::new(RefCell::new(Vec::new())))),
                b'l' => {
                    let items = self.pop_mark()?;
                    self.stack.push(Obj::List(Rc::new(RefCell::new(items))));
                }
                b'a' => {
                    let item = self.pop()?;
                    let target = self.top()?.clone();
                    self.push_items_to(&target, vec![item])?;
                }
                b'e' => {
                    let items = self.pop_mark()?;
                    let target = self.top()?.clone();
                    self.push_items_to(&target, items)?;
                }
                b')' => self.stack.push(Obj::Tuple(Rc::new(Vec::new()))),
                b't' => {
                    let items = self.pop_mark()?;
                    self.stack.push(Obj::Tuple(Rc::new(items)));
                }
                0x85..=0x87 => {
                    let n = (op - 0x84) as usize;
                    if self.stack.len() < n {
                        return Err(self.malformed("stack underflow in TUPLEn"));
                    }
                    let items = self.stack.split_off(self.stack.len() - n);
                    self.stack.push(Obj::Tuple(Rc::new(items)));
                }
                b'}' => self
                    .stack
                    .push(Obj::Dict(Rc::new(RefCell::new(Vec::new())))),
                b'd' => {
                    let items = self.pop_mark()?;
                    let d = Obj::Dict(Rc::new(RefCell::new(Vec::new())));
                    self.set_items(&d, items)?;
                    self.stack.push(d);
                }
                b's' => {
                    let v = self.pop()?;
                    let k = self.pop()?;
                    let target = self.top()?.clone();
                    self.set_items(&target, vec![k, v])?;
                }
                b'u' => {
                    let items = self.pop_mark()?;
                    let target = self.top()?.clone();
                    self.set_items(&target, items)?;
                }
                0x8f => self.stack.push(Obj::Set(Rc::new(RefCell::new(Vec::new())))),
                0x90 => {
                    let items = self.pop_mark()?;
                    let target = self.top()?.clone();
                    self.push_items_to(&target, items)?;
                }
                0x91 => {
                    let items = self.pop_mark()?;
                    self.stack.push(Obj::Set(Rc::new(RefCell::new(items))));
                }
                b'c' => {
                    let module = self.line()?.to_string();
                    let name = self.line()?.to_string();
                    self.stack.push(Obj::Global(Rc::new((module, name))));
                }
                0x93 => {
                    let name = self.pop()?;
                    let module = self.pop()?;
                    let (Obj::Str(module), Obj::Str(name)) = (module, name) else {
                        return Err(self.malformed("STACK_GLOBAL needs two strings"));
                    };
                    self.stack
                        .push(Obj::Global(Rc::new((module.to_string(), name.to_string()))));
                }
                b'R' | 0x81 => {
                    let args = self.pop()?;
                    let callable = self.pop()?;
                    let v = self.call(callable, args)?;
                    self.stack.push(v);
                }
                0x92 => {
                    let _kwargs = self.pop()?;
                    let args = self.pop()?;
                    let callable = self.pop()?;
                    let v = self.call(callable, args)?;
                    self.stack.push(v);
                }
                b'b' => {
                    let state = self.pop()?;
                    match self.top()? {
                        Obj::Instance(inst) => inst.borrow_mut().state = Some(state),
                        Obj::Dict(d) => {
                            // BUILD on a dict subclass instance: the state is its __dict__.
                            // A dict updated with itself is unchanged (and borrowing it
                            // twice would panic).
                            if let Obj::Dict(s) = &state {
                                if !Rc::ptr_eq(d, s) {
                                    d.borrow_mut().extend(s.borrow().iter().cloned());
                                }
                            }
                        }
                        _ => return Err(self.malformed("BUILD on an object that takes no state")),
                    }
                }
                b'g' => {
                    let key = self
                        .line()?
                        .trim()
                        .parse()
                        .map_err(|_| self.malformed("bad GET"))?;
                    let v = self.memo_get(key)?;
                    self.stack.push(v);
                }
                b'h' => {
                    let key = self.u8()? as u32;
                    let v = self.memo_get(key)?;
                    self.stack.push(v);
                }
                b'j' => {
                    let key = self.u32()?;
                    let v = self.memo_get(key)?;
                    self.stack.push(v);
                }
                b'p' => {
                    let key = self
                        .line()?
                        .trim()
                        .parse()
                        .map_err(|_| self.malformed("bad PUT"))?;
                    self.memo_put(key)?;
                }
                b'q' => {
                    let key = self.u8()? as u32;
                    self.memo_put(key)?;
                }
                b'r' => {
                    let key = self.u32()?;
                    self.memo_put(key)?;
                }
                0x94 => {
                    let key = self.memo.len() as u32;
                    self.memo_put(key)?;
                }
                _ => return Err(PickleError::UnknownOpcode { opcode: op, offset }),
            }
        }
    }

    /// REDUCE / NEWOBJ: builtins that hold plain data are evaluated, anything else is kept
    /// as a named instance for [`freeze`] to interpret (numpy) or return as an object.
    fn call(&self, callable: Obj, args: Obj) -> Result<Obj, PickleError> {
        let Obj::Global(g) = callable else {
            return Err(self.malformed("REDUCE on something that is not a class or function"));
        };
        let (module, name) = (g.0.as_str(), g.1.as_str());
        let builtin = matches!(module, "builtins" | "__builtin__");
        let args_vec: Vec<Obj> = match &args {
            Obj::Tuple(t) => t.as_ref().clone(),
            _ => Vec::new(),
        };
        match (module, name) {
            ("_codecs", "encode") => {
                // Protocol < 3 writes bytes as _codecs.encode(text, 'latin1').
                let Some(Obj::Str(text)) = args_vec.first() else {
                    return Err(self.malformed("_codecs.encode without a string"));
                };
                let mut out = Vec::with_capacity(text.len());
                for ch in text.chars() {
                    let c = ch as u32;
                    if c > 255 {
                        return Err(self.malformed("_codecs.encode of a non-latin1 string"));
                    }
                    out.push(c as u8);
                }
                Ok(Obj::Bytes(Rc::new(out)))
            }
            (_, "bytearray") | (_, "bytes") if builtin => match args_vec.first() {
                None => Ok(Obj::Bytes(Rc::new(Vec::new()))),
                Some(Obj::Bytes(b)) => Ok(Obj::Bytes(b.clone())),
                Some(Obj::Str(s)) => Ok(Obj::Bytes(Rc::new(
                    s.chars().map(|c| c as u32 as u8).collect(),
                ))),
                Some(Obj::List(l)) => {
                    let mut out = Vec::new();
                    for v in l.borrow().iter() {
                        match v {
                            Obj::Int(i) if (0..=255).contains(i) => out.push(*i as u8),
                            _ => return Err(self.malformed("bytearray of a list of non-bytes")),
                        }
                    }
                    Ok(Obj::Bytes(Rc::new(out)))
                }
                _ => Err(self.malformed("bytearray of an unsupported argument")),
            },
            (_, "set") | (_, "frozenset") if builtin => {
                let items = match args_vec.first() {
                    Some(Obj::List(l)) => l.borrow().clone(),
                    Some(Obj::Tuple(t)) => t.as_ref().clone(),
                    _ => Vec::new(),
                };
                Ok(Obj::Set(Rc::new(RefCell::new(items))))
            }
            ("collections", "OrderedDict") => Ok(Obj::Dict(Rc::new(RefCell::new(Vec::new())))),
            _ => Ok(Obj::Instance(Rc::new(RefCell::new(Instance {
                module: module.to_string(),
                name: name.to_string(),
                args,
                state: None,
            })))),
        }
    }
}

fn long_from_le(bytes: &[u8]) -> Option<i64> {
    if bytes.is_empty() {
        return Some(0);
    }
    let negative = bytes[bytes.len() - 1] & 0x80 != 0;
    let fill = if negative { 0xff } else { 0 };
    if bytes.len() > 8 && bytes[8..].iter().any(|&b| b != fill) {
        return None;
    }
    let mut buf = [fill; 8];
    let n = bytes.len().min(8);
    buf[..n].copy_from_slice(&bytes[..n]);
    let v = i64::from_le_bytes(buf);
    // A 9+ byte encoding whose low 8 bytes flip sign does not fit.
    if bytes.len() > 8 && (v < 0) != negative {
        return None;
    }
    Some(v)
}

fn unquote_python2_string(line: &str) -> Option<Vec<u8>> {
    let s = line.trim();
    let q = s.chars().next()?;
    if !(q == '\'' || q == '"') || s.len() < 2 || !s.ends_with(q) {
        return None;
    }
    let inner = &s[1..s.len() - 1];
    let mut out = Vec::new();
    let mut chars = inner.chars();
    while let Some(c) = chars.next() {
        if c != '\\' {
            let mut buf = [0; 4];
            out.extend_from_slice(c.encode_utf8(&mut buf).as_bytes());
            continue;
        }
        match chars.next()? {
            'n' => out.push(b'\n'),
            't' => out.push(b'\t'),
            'r' => out.push(b'\r'),
            '\\' => out.push(b'\\'),
            '\'' => out.push(b'\''),
            '"' => out.push(b'"'),
            'x' => {
                let h: String = chars.by_ref().take(2).collect();
                out.push(u8::from_str_radix(&h, 16).ok()?);
            }
            _ => return None,
        }
    }
    Some(out)
}

fn is_numpy_module(module: &str) -> bool {
    matches!(
        module,
        "numpy"
            | "numpy.core.multiarray"
            | "numpy._core.multiarray"
            | "numpy.core.numeric"
            | "numpy._core.numeric"
    )
}

fn freeze(obj: &Obj, depth: usize, budget: &std::cell::Cell<usize>) -> Result<Value, PickleError> {
    if depth > MAX_DEPTH {
        return Err(PickleError::TooDeep(MAX_DEPTH));
    }
    spend(budget, 1)?;
    let list = |items: &[Obj]| -> Result<Vec<Value>, PickleError> {
        items.iter().map(|o| freeze(o, depth + 1, budget)).collect()
    };
    Ok(match obj {
        Obj::None => Value::None,
        Obj::Bool(b) => Value::Bool(*b),
        Obj::Int(i) => Value::Int(*i),
        Obj::Float(f) => Value::Float(*f),
        Obj::Str(s) => {
            spend(budget, s.len())?;
            Value::Str(s.to_string())
        }
        Obj::Bytes(b) => {
            spend(budget, b.len())?;
            Value::Bytes(b.as_ref().clone())
        }
        Obj::List(l) => Value::List(list(&l.borrow())?),
        Obj::Tuple(t) => Value::Tuple(list(t)?),
        Obj::Set(s) => Value::Set(list(&s.borrow())?),
        Obj::Dict(d) => {
            let d = d.borrow();
            let mut out = Vec::with_capacity(d.len());
            for (k, v) in d.iter() {
                out.push((freeze(k, depth + 1, budget)?, freeze(v, depth + 1, budget)?));
            }
            Value::Dict(out)
        }
        Obj::Global(g) => Value::Global {
            module: g.0.clone(),
            name: g.1.clone(),
        },
        Obj::Instance(inst) => {
            let inst = inst.borrow();
            if is_numpy_module(&inst.module) {
                if let Some(v) = numpy_value(&inst, depth)? {
                    if let Value::Array(a) = &v {
                        spend(budget, a.data.len())?;
                    }
                    return Ok(v);
                }
            }
            Value::Object {
                module: inst.module.clone(),
                name: inst.name.clone(),
                args: Box::new(freeze(&inst.args, depth + 1, budget)?),
                state: inst
                    .state
                    .as_ref()
                    .map(|s| freeze(s, depth + 1, budget))
                    .transpose()?
                    .map(Box::new),
            }
        }
    })
}

fn tuple_items(obj: &Obj) -> Option<Vec<Obj>> {
    match obj {
        Obj::Tuple(t) => Some(t.as_ref().clone()),
        Obj::List(l) => Some(l.borrow().clone()),
        _ => None,
    }
}

fn numpy_err(what: impl Into<String>) -> PickleError {
    PickleError::Numpy(what.into())
}

/// Interprets numpy's reduce forms; `Ok(None)` for numpy objects that are not arrays.
fn numpy_value(inst: &Instance, depth: usize) -> Result<Option<Value>, PickleError> {
    match inst.name.as_str() {
        "_reconstruct" => {
            let state = inst
                .state
                .as_ref()
                .ok_or_else(|| numpy_err("_reconstruct without BUILD state"))?;
            let mut items =
                tuple_items(state).ok_or_else(|| numpy_err("array state is not a tuple"))?;
            if items.len() == 5 {
                items.remove(0); // the state's version number
            }
            let [shape, dtype, fortran, raw] = <[Obj; 4]>::try_from(items)
                .map_err(|_| numpy_err("array state has the wrong length"))?;
            let shape = shape_of(&shape)?;
            let dtype = dtype_of(&dtype)?;
            let fortran = matches!(fortran, Obj::Bool(true) | Obj::Int(1));
            let raw = match &raw {
                Obj::Bytes(b) => b.as_ref().clone(),
                Obj::Str(s) => s.chars().map(|c| c as u32 as u8).collect(),
                Obj::List(_) => return Err(numpy_err("object arrays are not supported")),
                _ => return Err(numpy_err("array data is not bytes")),
            };
            Ok(Some(Value::Array(decode_array(
                dtype, shape, fortran, &raw,
            )?)))
        }
        "_frombuffer" => {
            let items = tuple_items(&inst.args)
                .ok_or_else(|| numpy_err("_frombuffer arguments are not a tuple"))?;
            let [buf, dtype, shape, order] = <[Obj; 4]>::try_from(items)
                .map_err(|_| numpy_err("_frombuffer takes 4 arguments"))?;
            let Obj::Bytes(buf) = buf else {
                return Err(numpy_err("_frombuffer buffer is not bytes"));
            };
            let fortran = matches!(&order, Obj::Str(s) if s.as_ref() == "F");
            Ok(Some(Value::Array(decode_array(
                dtype_of(&dtype)?,
                shape_of(&shape)?,
                fortran,
                &buf,
            )?)))
        }
        "scalar" => {
            let items = tuple_items(&inst.args)
                .ok_or_else(|| numpy_err("scalar arguments are not a tuple"))?;
            let (Some(dtype), Some(Obj::Bytes(raw))) = (items.first(), items.get(1)) else {
                return Err(numpy_err("scalar needs a dtype and bytes"));
            };
            let arr = decode_array(dtype_of(dtype)?, vec![], false, raw)?;
            Ok(Some(match arr.dtype.kind {
                'f' => Value::Float(arr.data[0]),
                'b' => Value::Bool(arr.data[0] != 0.0),
                _ => Value::Int(arr.data[0] as i64),
            }))
        }
        _ => {
            let _ = depth;
            Ok(None)
        }
    }
}

fn shape_of(obj: &Obj) -> Result<Vec<usize>, PickleError> {
    let items = tuple_items(obj).ok_or_else(|| numpy_err("shape is not a tuple"))?;
    items
        .iter()
        .map(|d| match d {
            Obj::Int(n) if *n >= 0 => Ok(*n as usize),
            _ => Err(numpy_err("shape holds a non-integer")),
        })
        .collect()
}

fn dtype_of(obj: &Obj) -> Result<DType, PickleError> {
    let Obj::Instance(inst) = obj else {
        return Err(numpy_err("dtype is not a numpy.dtype"));
    };
    let inst = inst.borrow();
    if inst.name != "dtype" {
        return Err(numpy_err(format!(
            "expected numpy.dtype, found {}.{}",
            inst.module, inst.name
        )));
    }
    let args = tuple_items(&inst.args).unwrap_or_default();
    let Some(Obj::Str(code)) = args.first() else {
        return Err(numpy_err("dtype without a type code"));
    };
    let code = code.as_ref();
    let mut chars = code.chars();
    let kind = chars.next().ok_or_else(|| numpy_err("empty dtype code"))?;
    let itemsize: usize = chars
        .as_str()
        .parse()
        .map_err(|_| numpy_err(format!("unsupported dtype {code:?}")))?;
    if !matches!(
        (kind, itemsize),
        ('f', 2 | 4 | 8) | ('i' | 'u', 1 | 2 | 4 | 8) | ('b', 1)
    ) {
        return Err(numpy_err(format!("unsupported dtype {code:?}")));
    }
    // The BUILD state's second item is the byte order: '<', '>', '|' or '='.
    let big_endian = inst
        .state
        .as_ref()
        .and_then(tuple_items)
        .and_then(|s| match s.get(1) {
            Some(Obj::Str(o)) => Some(o.as_ref() == ">"),
            _ => None,
        })
        .unwrap_or(false);
    Ok(DType {
        kind,
        itemsize,
        big_endian,
    })
}

/// Converts raw array bytes to f64 values in C order.
pub fn decode_array(
    dtype: DType,
    shape: Vec<usize>,
    fortran: bool,
    raw: &[u8],
) -> Result<NdArray, PickleError> {
    let count = shape
        .iter()
        .try_fold(1usize, |a, &d| a.checked_mul(d))
        .ok_or_else(|| numpy_err("array too large"))?;
    let expected = count
        .checked_mul(dtype.itemsize)
        .ok_or_else(|| numpy_err("array too large"))?;
    if raw.len() != expected {
        return Err(numpy_err(format!(
            "shape {shape:?} of {}{} needs {expected} bytes, found {}",
            dtype.kind,
            dtype.itemsize,
            raw.len()
        )));
    }
    let mut data: Vec<f64> = raw
        .chunks_exact(dtype.itemsize)
        .map(|c| element(dtype, c))
        .collect();
    if fortran && shape.len() > 1 {
        data = fortran_to_c(&data, &shape);
    }
    Ok(NdArray { dtype, shape, data })
}

fn element(dtype: DType, c: &[u8]) -> f64 {
    let mut b = [0u8; 8];
    b[..c.len()].copy_from_slice(c);
    if dtype.big_endian {
        b[..c.len()].reverse();
    }
    match (dtype.kind, dtype.itemsize) {
        ('f', 2) => half::f16::from_le_bytes([b[0], b[1]]).to_f64(),
        ('f', 4) => f32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
        ('f', _) => f64::from_le_bytes(b),
        ('i', 1) => b[0] as i8 as f64,
        ('i', 2) => i16::from_le_bytes([b[0], b[1]]) as f64,
        ('i', 4) => i32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
        ('i', _) => i64::from_le_bytes(b) as f64,
        _ => u64::from_le_bytes(b) as f64,
    }
}

/// Reorders column-major (Fortran) data of `shape` into row-major order.
pub fn fortran_to_c<T: Copy>(data: &[T], shape: &[usize]) -> Vec<T> {
    let n = data.len();
    let mut out = Vec::with_capacity(n);
    let mut idx = vec![0usize; shape.len()];
    // Fortran strides: the first axis varies fastest.
    let mut fstrides = vec![1usize; shape.len()];
    for i in 1..shape.len() {
        fstrides[i] = fstrides[i - 1] * shape[i - 1];
    }
    for _ in 0..n {
        let off: usize = idx.iter().zip(&fstrides).map(|(i, s)| i * s).sum();
        out.push(data[off]);
        for ax in (0..shape.len()).rev() {
            idx[ax] += 1;
            if idx[ax] < shape[ax] {
                break;
            }
            idx[ax] = 0;
        }
    }
    out
}

impl Value {
    /// The value under a string key of a dict.
    pub fn get(&self, key: &str) -> Option<&Value> {
        match self {
            Value::Dict(items) => items
                .iter()
                .find(|(k, _)| matches!(k, Value::Str(s) if s == key))
                .map(|(_, v)| v),
            _ => None,
        }
    }

    /// A number as f64 (ints, floats, bools).
    pub fn as_f64(&self) -> Option<f64> {
        match self {
            Value::Int(i) => Some(*i as f64),
            Value::Float(f) => Some(*f),
            Value::Bool(b) => Some(*b as u8 as f64),
            Value::Array(a) if a.shape.is_empty() => a.data.first().copied(),
            _ => None,
        }
    }

    /// A short name of the value's kind, for error messages.
    pub fn kind(&self) -> &'static str {
        match self {
            Value::None => "None",
            Value::Bool(_) => "bool",
            Value::Int(_) => "int",
            Value::Float(_) => "float",
            Value::Str(_) => "str",
            Value::Bytes(_) => "bytes",
            Value::List(_) => "list",
            Value::Tuple(_) => "tuple",
            Value::Dict(_) => "dict",
            Value::Set(_) => "set",
            Value::Array(_) => "numpy array",
            Value::Global { .. } => "class reference",
            Value::Object { .. } => "object",
        }
    }

    /// Flattens numbers, nested lists/tuples of numbers, numpy arrays, and lists of numpy
    /// arrays into one row-major array with its shape. Ragged nesting gives `None`.
    pub fn to_dense(&self) -> Option<(Vec<usize>, Vec<f64>)> {
        match self {
            Value::Array(a) => Some((a.shape.clone(), a.data.clone())),
            Value::List(items) | Value::Tuple(items) => {
                let mut shape: Option<Vec<usize>> = None;
                let mut data = Vec::new();
                for item in items {
                    let (s, d) = item.to_dense()?;
                    match &shape {
                        None => shape = Some(s),
                        Some(prev) if *prev == s => {}
                        Some(_) => return None,
                    }
                    data.extend(d);
                }
                let mut full = vec![items.len()];
                full.extend(shape.unwrap_or_default());
                Some((full, data))
            }
            other => other.as_f64().map(|v| (vec![], vec![v])),
        }
    }
}

// ---------------------------------------------------------------------------------------
// Writer

/// Encodes a value as a protocol-4 pickle that Python's `pickle.load` reads (numpy arrays
/// need numpy installed there). Arrays are written as float64 unless their dtype is `f4`.
/// [`Value::Object`] and [`Value::Global`] are written as class references and REDUCE calls.
pub fn to_bytes(value: &Value) -> Vec<u8> {
    let mut out = vec![0x80, 4];
    write_value(value, &mut out);
    out.push(b'.');
    out
}

fn write_str(s: &str, out: &mut Vec<u8>) {
    if s.len() < 256 {
        out.push(0x8c);
        out.push(s.len() as u8);
    } else {
        out.push(b'X');
        out.extend_from_slice(&(s.len() as u32).to_le_bytes());
    }
    out.extend_from_slice(s.as_bytes());
}

fn write_bytes(b: &[u8], out: &mut Vec<u8>) {
    if b.len() < 256 {
        out.push(b'C');
        out.push(b.len() as u8);
    } else if b.len() <= u32::MAX as usize {
        out.push(b'B');
        out.extend_from_slice(&(b.len() as u32).to_le_bytes());
    } else {
        out.push(0x8e);
        out.extend_from_slice(&(b.len() as u64).to_le_bytes());
    }
    out.extend_from_slice(b);
}

fn write_global(module: &str, name: &str, out: &mut Vec<u8>) {
    out.push(b'c');
    out.extend_from_slice(module.as_bytes());
    out.push(b'\n');
    out.extend_from_slice(name.as_bytes());
    out.push(b'\n');
}

fn write_array(a: &NdArray, out: &mut Vec<u8>) {
    let f32_data = a.dtype.kind == 'f' && a.dtype.itemsize == 4;
    // numpy.core.multiarray._reconstruct(numpy.ndarray, (0,), b'b') then BUILD with
    // (1, shape, dtype, is_fortran, raw): numpy's own protocol 2-4 form.
    write_global("numpy.core.multiarray", "_reconstruct", out);
    write_global("numpy", "ndarray", out);
    out.extend_from_slice(&[b'K', 0, 0x85]);
    write_bytes(b"b", out);
    out.extend_from_slice(&[0x87, b'R']);
    out.push(b'(');
    out.extend_from_slice(&[b'K', 1]);
    out.push(b'(');
    for &d in &a.shape {
        write_int(d as i64, out);
    }
    out.push(b't');
    write_global("numpy", "dtype", out);
    write_str(if f32_data { "f4" } else { "f8" }, out);
    out.extend_from_slice(&[0x89, 0x88, 0x87, b'R']);
    out.push(b'(');
    out.extend_from_slice(&[b'K', 3]);
    write_str("<", out);
    out.extend_from_slice(b"NNN");
    write_int(-1, out);
    write_int(-1, out);
    write_int(0, out);
    out.extend_from_slice(b"tb");
    out.push(0x89);
    let raw: Vec<u8> = if f32_data {
        a.data
            .iter()
            .flat_map(|&v| (v as f32).to_le_bytes())
            .collect()
    } else {
        a.data.iter().flat_map(|&v| v.to_le_bytes()).collect()
    };
    write_bytes(&raw, out);
    out.extend_from_slice(b"tb");
}

fn write_int(v: i64, out: &mut Vec<u8>) {
    if (0..256).contains(&v) {
        out.extend_from_slice(&[b'K', v as u8]);
    } else if i32::try_from(v).is_ok() {
        out.push(b'J');
        out.extend_from_slice(&(v as i32).to_le_bytes());
    } else {
        out.extend_from_slice(&[0x8a, 8]);
        out.extend_from_slice(&v.to_le_bytes());
    }
}

fn write_value(value: &Value, out: &mut Vec<u8>) {
    match value {
        Value::None => out.push(b'N'),
        Value::Bool(b) => out.push(if *b { 0x88 } else { 0x89 }),
        Value::Int(i) => write_int(*i, out),
        Value::Float(f) => {
            out.push(b'G');
            out.extend_from_slice(&f.to_be_bytes());
        }
        Value::Str(s) => write_str(s, out),
        Value::Bytes(b) => write_bytes(b, out),
        Value::List(items) => {
            out.push(b']');
            if !items.is_empty() {
                out.push(b'(');
                items.iter().for_each(|v| write_value(v, out));
                out.push(b'e');
            }
        }
        Value::Tuple(items) => {
            out.push(b'(');
            items.iter().for_each(|v| write_value(v, out));
            out.push(b't');
        }
        Value::Set(items) => {
            out.push(0x8f);
            if !items.is_empty() {
                out.push(b'(');
                items.iter().for_each(|v| write_value(v, out));
                out.push(0x90);
            }
        }
        Value::Dict(items) => {
            out.push(b'}');
            if !items.is_empty() {
                out.push(b'(');
                for (k, v) in items {
                    write_value(k, out);
                    write_value(v, out);
                }
                out.push(b'u');
            }
        }
        Value::Array(a) => write_array(a, out),
        Value::Global { module, name } => write_global(module, name, out),
        Value::Object {
            module,
            name,
            args,
            state,
        } => {
            write_global(module, name, out);
            write_value(args, out);
            out.push(b'R');
            if let Some(s) = state {
                write_value(s, out);
                out.push(b'b');
            }
        }
    }
}

impl NdArray {
    /// A float64 array of `shape` from row-major values.
    pub fn f64(shape: Vec<usize>, data: Vec<f64>) -> Self {
        NdArray {
            dtype: DType {
                kind: 'f',
                itemsize: 8,
                big_endian: false,
            },
            shape,
            data,
        }
    }
    /// A float32 array of `shape` from row-major values (stored as f64 here, written as f4).
    pub fn f32(shape: Vec<usize>, data: Vec<f64>) -> Self {
        NdArray {
            dtype: DType {
                kind: 'f',
                itemsize: 4,
                big_endian: false,
            },
            shape,
            data,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Decodes `data` as `from_bytes` does, and says whether the list it built (the root, or
    /// what is on the stack when the run fails) is still alive once the machine is gone.
    fn container_outlives_decoding(data: &[u8]) -> bool {
        let mut machine = Machine::new(data);
        let _ = machine.decode();
        let handle = match machine.stack.last() {
            Some(Obj::List(l)) => Rc::downgrade(l),
            other => panic!("expected a list on the stack, found {other:?}"),
        };
        drop(machine);
        handle.upgrade().is_some()
    }

    #[test]
    fn self_containing_pickles_are_freed() {
        // x = []; x.append(x), as Python pickles it (memo), and the same through DUP.
        assert!(!container_outlives_decoding(b"\x80\x02]q\x00h\x00a."));
        assert!(!container_outlives_decoding(b"\x80\x02]2a."));
        // A list holding a dict holding the list; and an unfinished pickle (no STOP).
        assert!(!container_outlives_decoding(
            b"\x80\x02]q\x00}q\x01X\x01\x00\x00\x00ah\x00sa."
        ));
        assert!(!container_outlives_decoding(b"\x80\x02]2a"));
        // Python refuses nothing here; the cyclic value itself is too deep to copy out.
        assert!(from_bytes(b"\x80\x02]q\x00h\x00a.").is_err());
    }

    #[test]
    fn writer_round_trips_through_reader() {
        let v = Value::Dict(vec![
            (
                Value::Str("a".into()),
                Value::List(vec![Value::Int(1), Value::Int(-70000), Value::Float(2.5)]),
            ),
            (
                Value::Str("b".into()),
                Value::Tuple(vec![
                    Value::Bool(true),
                    Value::None,
                    Value::Bytes(vec![0, 1, 255]),
                ]),
            ),
            (
                Value::Str("arr".into()),
                Value::Array(NdArray::f64(vec![2, 3], vec![1., 2., 3., 4., 5., 6.])),
            ),
            (
                Value::Str("f32".into()),
                Value::Array(NdArray::f32(vec![2], vec![0.5, -1.25])),
            ),
            (Value::Str("big".into()), Value::Int(1 << 40)),
        ]);
        assert_eq!(from_bytes(&to_bytes(&v)).unwrap(), v);
    }

    #[test]
    fn fortran_reorder() {
        // A 2x3 matrix [[1,2,3],[4,5,6]] in column-major order is 1,4,2,5,3,6.
        assert_eq!(
            fortran_to_c(&[1, 4, 2, 5, 3, 6], &[2, 3]),
            vec![1, 2, 3, 4, 5, 6]
        );
    }

    #[test]
    fn long_decoding() {
        assert_eq!(long_from_le(&[0xff]), Some(-1));
        assert_eq!(long_from_le(&[0x00, 0x01]), Some(256));
        assert_eq!(long_from_le(&[0; 12]), Some(0));
        assert_eq!(long_from_le(&[0, 0, 0, 0, 0, 0, 0, 0, 1]), None);
    }
}
