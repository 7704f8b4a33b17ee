//! A Python pickle reader that executes nothing: it runs the pickle machine's opcodes
//! (protocols 0–4, as `torch.save` writes them) into a tree of plain values, where a
//! call (`REDUCE`, `NEWOBJ`, `BUILD`) is recorded as a node naming its callable — never
//! looked up, never run. The torch-file reader then interprets the few callables it
//! knows (tensor and parameter rebuilds, `OrderedDict`) and refuses everything else.
//!
//! Every length read from the file is checked against what is left of it before
//! anything is allocated, and the tree is bounded, so a hostile or damaged file ends in
//! a [`PickleError`] naming the byte offset, never a panic or a huge allocation.

use std::fmt;

/// Index of a value in [`Pickle::nodes`].
pub type Id = usize;

/// Most values one pickle may create (a GR-ConvNet module needs a few thousand).
pub const MAX_NODES: usize = 1 << 22;

/// One value of the pickle's object tree.
#[derive(Debug, Clone, PartialEq)]
pub enum Value {
    /// `None`.
    None,
    /// `True` / `False`.
    Bool(bool),
    /// An int that fits 64 bits.
    Int(i64),
    /// A longer int, little-endian two's complement bytes.
    BigInt(Vec<u8>),
    /// A float.
    Float(f64),
    /// A str.
    Str(String),
    /// bytes / bytearray / a protocol-0 str.
    Bytes(Vec<u8>),
    /// A tuple.
    Tuple(Vec<Id>),
    /// A list.
    List(Vec<Id>),
    /// A dict, in insertion order.
    Dict(Vec<(Id, Id)>),
    /// A set or frozenset.
    Set(Vec<Id>),
    /// A reference to `module.name` (not imported).
    Global {
        /// Module path.
        module: String,
        /// Name in it.
        name: String,
    },
    /// `func(*args)` or `cls.__new__(cls, *args)`, recorded, not run; with what
    /// `BUILD`, `SETITEMS` and `APPENDS` then added to the result.
    Call {
        /// The callable (usually a [`Value::Global`]).
        func: Id,
        /// The argument tuple.
        args: Id,
        /// `BUILD`'s state, if any.
        state: Option<Id>,
        /// Items set on the result (an `OrderedDict`'s entries).
        items: Vec<(Id, Id)>,
        /// Items appended to the result.
        list: Vec<Id>,
    },
    /// A persistent id (`BINPERSID`): the torch file's reference to a storage.
    Persistent(Id),
}

/// Why a pickle could not be read.
#[derive(Debug, Clone, PartialEq)]
pub struct PickleError {
    /// Byte offset of the opcode at fault.
    pub offset: usize,
    /// What was wrong.
    pub msg: String,
}

impl fmt::Display for PickleError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "pickle byte {}: {}", self.offset, self.msg)
    }
}

/// A read pickle: every value it created and the one it returned.
#[derive(Debug, Clone)]
pub struct Pickle {
    /// The values, by id.
    pub nodes: Vec<Value>,
    /// The returned value.
    pub root: Id,
    /// Offset just past the `STOP` opcode (legacy torch files put several pickles and
    /// raw storages one after the other).
    pub end: usize,
}

impl Pickle {
    /// The value `id`.
    pub fn get(&self, id: Id) -> &Value {
        &self.nodes[id]
    }

    /// The str value of `id`, if it is one.
    pub fn str(&self, id: Id) -> Option<&str> {
        match self.get(id) {
            Value::Str(s) => Some(s),
            _ => None,
        }
    }

    /// The int value of `id` (bools count as 0 / 1).
    pub fn int(&self, id: Id) -> Option<i64> {
        match self.get(id) {
            Value::Int(i) => Some(*i),
            Value::Bool(b) => Some(*b as i64),
            _ => None,
        }
    }

    /// The elements of a tuple or list.
    pub fn seq(&self, id: Id) -> Option<&[Id]> {
        match self.get(id) {
            Value::Tuple(v) | Value::List(v) => Some(v),
            _ => None,
        }
    }

    /// `module.name` of a global.
    pub fn global(&self, id: Id) -> Option<String> {
        match self.get(id) {
            Value::Global { module, name } => Some(format!("{module}.{name}")),
            _ => None,
        }
    }

    /// A short description of a value for error messages.
    pub fn describe(&self, id: Id) -> String {
        match self.get(id) {
            Value::None => "None".into(),
            Value::Bool(b) => format!("{b}"),
            Value::Int(i) => format!("{i}"),
            Value::BigInt(_) => "a big int".into(),
            Value::Float(x) => format!("{x}"),
            Value::Str(s) => format!("{s:?}"),
            Value::Bytes(b) => format!("{} bytes", b.len()),
            Value::Tuple(v) => format!("a tuple of {}", v.len()),
            Value::List(v) => format!("a list of {}", v.len()),
            Value::Dict(v) => format!("a dict of {}", v.len()),
            Value::Set(v) => format!("a set of {}", v.len()),
            Value::Global { module, name } => format!("{module}.{name}"),
            Value::Call { func, .. } => format!("a call of {}", self.describe(*func)),
            Value::Persistent(_) => "a persistent id".into(),
        }
    }
}

enum Slot {
    Mark,
    Val(Id),
}

struct Machine<'a> {
    data: &'a [u8],
    pos: usize,
    op_at: usize,
    nodes: Vec<Value>,
    stack: Vec<Slot>,
    memo: std::collections::HashMap<u64, Id>,
}

impl<'a> Machine<'a> {
    fn err(&self, msg: impl Into<String>) -> PickleError {
        PickleError { offset: self.op_at, msg: msg.into() }
    }

    fn take(&mut self, n: usize) -> Result<&'a [u8], PickleError> {
        if n > self.data.len() - self.pos {
            return Err(self.err(format!(
                "wants {n} bytes, {} left: the file is truncated",
                self.data.len() - self.pos
            )));
        }
        let s = &self.data[self.pos..self.pos + n];
        self.pos += n;
        Ok(s)
    }

    fn uint(&mut self, n: usize) -> Result<u64, PickleError> {
        let b = self.take(n)?;
        Ok(b.iter().rev().fold(0u64, |a, &x| (a << 8) | x as u64))
    }

    fn line(&mut self) -> Result<&'a str, PickleError> {
        let rest = &self.data[self.pos..];
        let n = rest.iter().position(|&b| b == b'\n').ok_or_else(|| self.err("unterminated text line"))?;
        let s = std::str::from_utf8(&rest[..n]).map_err(|_| self.err("text line is not UTF-8"))?;
        self.pos += n + 1;
        Ok(s)
    }

    fn push(&mut self, v: Value) -> Result<(), PickleError> {
        if self.nodes.len() >= MAX_NODES {
            return Err(self.err(format!("more than {MAX_NODES} values")));
        }
        self.nodes.push(v);
        self.stack.push(Slot::Val(self.nodes.len() - 1));
        Ok(())
    }

    fn pop(&mut self) -> Result<Id, PickleError> {
        match self.stack.pop() {
            Some(Slot::Val(id)) => Ok(id),
            Some(Slot::Mark) => Err(self.err("a mark where a value was expected")),
            None => Err(self.err("stack underflow")),
        }
    }

    fn top(&self) -> Result<Id, PickleError> {
        match self.stack.last() {
            Some(Slot::Val(id)) => Ok(*id),
            _ => Err(self.err("no value on the stack")),
        }
    }

    fn pop_mark(&mut self) -> Result<Vec<Id>, PickleError> {
        let mut out = Vec::new();
        loop {
            match self.stack.pop() {
                Some(Slot::Val(id)) => out.push(id),
                Some(Slot::Mark) => break,
                None => return Err(self.err("no mark on the stack")),
            }
        }
        out.reverse();
        Ok(out)
    }

    fn str_value(&self, b: &[u8]) -> Result<Value, PickleError> {
        String::from_utf8(b.to_vec()).map(Value::Str).map_err(|_| self.err("a str that is not UTF-8"))
    }

    fn pairs(&self, v: Vec<Id>) -> Result<Vec<(Id, Id)>, PickleError> {
        if !v.len().is_multiple_of(2) {
            return Err(self.err("an odd number of items for a dict"));
        }
        Ok(v.chunks_exact(2).map(|c| (c[0], c[1])).collect())
    }

    fn set_items(&mut self, target: Id, items: Vec<(Id, Id)>) -> Result<(), PickleError> {
        match &mut self.nodes[target] {
            Value::Dict(d) => d.extend(items),
            Value::Call { items: i, .. } => i.extend(items),
            _ => return Err(self.err("SETITEMS on a value that is not a dict")),
        }
        Ok(())
    }

    fn append(&mut self, target: Id, items: Vec<Id>) -> Result<(), PickleError> {
        match &mut self.nodes[target] {
            Value::List(l) | Value::Set(l) => l.extend(items),
            Value::Call { list, .. } => list.extend(items),
            _ => return Err(self.err("APPEND on a value that is not a list")),
        }
        Ok(())
    }

    fn memo_put(&mut self, key: u64) -> Result<(), PickleError> {
        let id = self.top()?;
        if self.memo.len() >= MAX_NODES {
            return Err(self.err("memo too large"));
        }
        self.memo.insert(key, id);
        Ok(())
    }

    fn memo_get(&mut self, key: u64) -> Result<(), PickleError> {
        let id = *self.memo.get(&key).ok_or_else(|| self.err(format!("memo key {key} was never stored")))?;
        self.stack.push(Slot::Val(id));
        Ok(())
    }

    fn call(&mut self, func: Id, args: Id) -> Result<(), PickleError> {
        self.push(Value::Call { func, args, state: None, items: Vec::new(), list: Vec::new() })
    }

    /// Runs opcodes until `STOP`.
    fn run(mut self) -> Result<Pickle, PickleError> {
        loop {
            self.op_at = self.pos;
            let op = *self.take(1)?.first().expect("one byte");
            match op {
                0x80 => {
                    let v = self.take(1)?[0];
                    if v > 5 {
                        return Err(self.err(format!("pickle protocol {v} is unknown")));
                    }
                }
                0x95 => {
                    self.take(8)?;
                }
                b'.' => {
                    let root = self.pop()?;
                    return Ok(Pickle { nodes: self.nodes, root, end: self.pos });
                }
                b'(' => self.stack.push(Slot::Mark),
                b'N' => self.push(Value::None)?,
                0x88 => self.push(Value::Bool(true))?,
                0x89 => self.push(Value::Bool(false))?,
                b'J' => {
                    let v = self.uint(4)? as u32 as i32;
                    self.push(Value::Int(v as i64))?
                }
                b'K' => {
                    let v = self.uint(1)?;
                    self.push(Value::Int(v as i64))?
                }
                b'M' => {
                    let v = self.uint(2)?;
                    self.push(Value::Int(v as i64))?
                }
                0x8a | 0x8b => {
                    let n = if op == 0x8a { self.uint(1)? } else { self.uint(4)? } as usize;
                    let b = self.take(n)?;
                    let v = if n <= 8 {
                        let neg = b.last().is_some_and(|&x| x & 0x80 != 0);
                        let mut buf = [if neg { 0xff } else { 0 }; 8];
                        buf[..n].copy_from_slice(b);
                        Value::Int(i64::from_le_bytes(buf))
                    } else {
                        Value::BigInt(b.to_vec())
                    };
                    self.push(v)?
                }
                b'I' | b'L' => {
                    let l = self.line()?.trim_end_matches('L');
                    let v = match l {
                        "00" => Value::Bool(false),
                        "01" => Value::Bool(true),
                        _ => Value::Int(l.parse().map_err(|_| self.err(format!("bad int {l:?}")))?),
                    };
                    self.push(v)?
                }
                b'G' => {
                    let b = self.take(8)?;
                    self.push(Value::Float(f64::from_be_bytes(b.try_into().expect("8 bytes"))))?
                }
                b'F' => {
                    let l = self.line()?;
                    let v = l.parse().map_err(|_| self.err(format!("bad float {l:?}")))?;
                    self.push(Value::Float(v))?
                }
                b'X' | 0x8c | 0x8d => {
                    let n = match op {
                        0x8c => self.uint(1)?,
                        b'X' => self.uint(4)?,
                        _ => self.uint(8)?,
                    };
                    let b = self.take(usize::try_from(n).unwrap_or(usize::MAX))?;
                    let v = self.str_value(b)?;
                    self.push(v)?
                }
                b'V' => {
                    let l = self.line()?.to_string();
                    self.push(Value::Str(l))?
                }
                b'T' | b'U' | b'B' | b'C' | 0x8e | 0x96 => {
                    let n = match op {
                        b'U' | b'C' => self.uint(1)?,
                        b'T' | b'B' => self.uint(4)?,
                        _ => self.uint(8)?,
                    };
                    let b = self.take(usize::try_from(n).unwrap_or(usize::MAX))?;
                    self.push(Value::Bytes(b.to_vec()))?
                }
                b'S' => {
                    let l = self.line()?;
                    let v = l.trim_matches(|c| c == '\'' || c == '"').to_string();
                    self.push(Value::Str(v))?
                }
                b'}' => self.push(Value::Dict(Vec::new()))?,
                b']' => self.push(Value::List(Vec::new()))?,
                b')' => self.push(Value::Tuple(Vec::new()))?,
                0x8f => self.push(Value::Set(Vec::new()))?,
                b't' => {
                    let v = self.pop_mark()?;
                    self.push(Value::Tuple(v))?
                }
                0x85..=0x87 => {
                    let n = (op - 0x84) as usize;
                    let mut v = (0..n).map(|_| self.pop()).collect::<Result<Vec<_>, _>>()?;
                    v.reverse();
                    self.push(Value::Tuple(v))?
                }
                b'l' => {
                    let v = self.pop_mark()?;
                    self.push(Value::List(v))?
                }
                b'd' => {
                    let v = self.pop_mark()?;
                    let p = self.pairs(v)?;
                    self.push(Value::Dict(p))?
                }
                0x91 => {
                    let v = self.pop_mark()?;
                    self.push(Value::Set(v))?
                }
                b'a' => {
                    let v = self.pop()?;
                    let t = self.top()?;
                    self.append(t, vec![v])?
                }
                b'e' | 0x90 => {
                    let v = self.pop_mark()?;
                    let t = self.top()?;
                    self.append(t, v)?
                }
                b's' => {
                    let v = self.pop()?;
                    let k = self.pop()?;
                    let t = self.top()?;
                    self.set_items(t, vec![(k, v)])?
                }
                b'u' => {
                    let v = self.pop_mark()?;
                    let p = self.pairs(v)?;
                    let t = self.top()?;
                    self.set_items(t, p)?
                }
                b'c' => {
                    let module = self.line()?.to_string();
                    let name = self.line()?.to_string();
                    self.push(Value::Global { module, name })?
                }
                0x93 => {
                    let name = self.pop()?;
                    let module = self.pop()?;
                    let owned = |id: Id| match &self.nodes[id] {
                        Value::Str(s) => Some(s.clone()),
                        _ => None,
                    };
                    let (Some(m), Some(n)) = (owned(module), owned(name)) else {
                        return Err(self.err("STACK_GLOBAL needs two strs"));
                    };
                    self.push(Value::Global { module: m, name: n })?
                }
                b'R' | 0x81 => {
                    let args = self.pop()?;
                    let func = self.pop()?;
                    self.call(func, args)?
                }
                0x92 => {
                    let _kwargs = self.pop()?;
                    let args = self.pop()?;
                    let func = self.pop()?;
                    self.call(func, args)?
                }
                b'o' => {
                    let v = self.pop_mark()?;
                    let (&func, rest) = v.split_first().ok_or_else(|| self.err("OBJ without a class"))?;
                    self.nodes.push(Value::Tuple(rest.to_vec()));
                    let args = self.nodes.len() - 1;
                    self.call(func, args)?
                }
                b'i' => {
                    let module = self.line()?.to_string();
                    let name = self.line()?.to_string();
                    let v = self.pop_mark()?;
                    self.nodes.push(Value::Global { module, name });
                    let func = self.nodes.len() - 1;
                    self.nodes.push(Value::Tuple(v));
                    let args = self.nodes.len() - 1;
                    self.call(func, args)?
                }
                b'b' => {
                    let s = self.pop()?;
                    let t = self.top()?;
                    match &mut self.nodes[t] {
                        Value::Call { state, .. } => *state = Some(s),
                        _ => return Err(self.err("BUILD on a value that was not made by a call")),
                    }
                }
                b'Q' => {
                    let p = self.pop()?;
                    self.push(Value::Persistent(p))?
                }
                b'P' => {
                    let l = self.line()?.to_string();
                    self.nodes.push(Value::Str(l));
                    let p = self.nodes.len() - 1;
                    self.push(Value::Persistent(p))?
                }
                b'q' => {
                    let k = self.uint(1)?;
                    self.memo_put(k)?
                }
                b'r' => {
                    let k = self.uint(4)?;
                    self.memo_put(k)?
                }
                b'p' => {
                    let l = self.line()?;
                    let k = l.parse().map_err(|_| self.err(format!("bad memo key {l:?}")))?;
                    self.memo_put(k)?
                }
                0x94 => {
                    let k = self.memo.len() as u64;
                    self.memo_put(k)?
                }
                b'h' => {
                    let k = self.uint(1)?;
                    self.memo_get(k)?
                }
                b'j' => {
                    let k = self.uint(4)?;
                    self.memo_get(k)?
                }
                b'g' => {
                    let l = self.line()?;
                    let k = l.parse().map_err(|_| self.err(format!("bad memo key {l:?}")))?;
                    self.memo_get(k)?
                }
                b'0' => {
                    self.stack.pop().ok_or_else(|| self.err("POP on an empty stack"))?;
                }
                b'1' => {
                    self.pop_mark()?;
                }
                b'2' => {
                    let t = self.top()?;
                    self.stack.push(Slot::Val(t))
                }
                other => {
                    return Err(self.err(format!(
                        "opcode 0x{other:02x} is not read (not a pickle, or an unsupported one)"
                    )))
                }
            }
        }
    }
}

/// Reads one pickle starting at byte `start` of `data`.
pub fn read(data: &[u8], start: usize) -> Result<Pickle, PickleError> {
    if start > data.len() {
        return Err(PickleError { offset: start, msg: "starts past the end of the file".into() });
    }
    Machine { data, pos: start, op_at: start, nodes: Vec::new(), stack: Vec::new(), memo: Default::default() }
        .run()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_python_values_by_hand() {
        // pickle.dumps({'a': [1, -2, 3.5], 'b': ('x', None, True, 2**70)}, protocol=2)
        let mut p = vec![0x80, 2, b'}', b'q', 0, b'(', b'X', 1, 0, 0, 0, b'a', b']', b'q', 1, b'(', b'K', 1];
        p.extend([b'J', 0xfe, 0xff, 0xff, 0xff, b'G']);
        p.extend(3.5f64.to_be_bytes());
        p.extend([b'e', b'X', 1, 0, 0, 0, b'b', b'(', 0x8c, 1, b'x', b'N', 0x88]);
        p.extend([0x8a, 9, 0, 0, 0, 0, 0, 0, 0, 0, 0x40, b't', b'q', 2, b'u', b'.']);
        let k = read(&p, 0).unwrap();
        assert_eq!(k.end, p.len());
        let Value::Dict(d) = k.get(k.root) else { panic!("{:?}", k.get(k.root)) };
        assert_eq!(k.str(d[0].0), Some("a"));
        let l = k.seq(d[0].1).unwrap();
        assert_eq!((k.int(l[0]), k.int(l[1]), k.get(l[2])), (Some(1), Some(-2), &Value::Float(3.5)));
        let t = k.seq(d[1].1).unwrap();
        assert_eq!((k.str(t[0]), k.get(t[1]), k.int(t[2])), (Some("x"), &Value::None, Some(1)));
        assert!(matches!(k.get(t[3]), Value::BigInt(b) if b.len() == 9));
    }

    #[test]
    fn calls_are_recorded_not_run() {
        // pickle.dumps of an object whose __reduce__ is (os.system, ('echo hi',)), protocol 0.
        let p = b"cposix\nsystem\np0\n(Vecho hi\np1\ntp2\nRp3\n.";
        let k = read(p, 0).unwrap();
        let Value::Call { func, args, .. } = k.get(k.root) else { panic!() };
        assert_eq!(k.global(*func).as_deref(), Some("posix.system"));
        assert_eq!(k.str(k.seq(*args).unwrap()[0]), Some("echo hi"));
        assert!(k.describe(k.root).contains("posix.system"));
    }

    #[test]
    fn damage_is_an_error_with_its_offset() {
        let p = b"cposix\nsystem\np0\n(Vecho hi\np1\ntp2\nRp3\n.";
        for cut in 0..p.len() - 1 {
            let e = read(&p[..cut], 0).unwrap_err();
            assert!(e.offset <= cut, "{cut}: {e}");
        }
        let e = read(&[0x80, 2, b'X', 0xff, 0xff, 0xff, 0x7f, b'a'], 0).unwrap_err();
        assert!(e.msg.contains("truncated") && e.offset == 2, "{e}");
        assert!(read(b"\x04\x03", 0).unwrap_err().msg.contains("opcode 0x04"));
        assert!(read(b"h\x05.", 0).unwrap_err().msg.contains("memo key 5"));
        assert!(read(b"0.", 0).is_err() && read(b"(.", 0).is_err() && read(b"a.", 0).is_err());
        assert!(read(b"", 3).is_err());
    }
}
