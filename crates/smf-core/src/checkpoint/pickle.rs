//! A reader for PyTorch's zip checkpoint format (`torch.save`, PyTorch ≥ 1.6): a small pickle
//! virtual machine that understands the opcodes `torch.save` emits (protocols 0–4), rebuilds
//! tensors from their storages in `<archive>/data/<key>`, and returns the object tree.
//! Unknown classes (numpy arrays, optimizer objects, ...) become opaque [`Value::Object`]s, so a
//! training checkpoint with extra state still yields its state dict.

use std::collections::HashMap;
use std::io::Read;
use tch::{Kind, Tensor};

/// A Python object as far as checkpoints need it.
#[derive(Debug)]
pub enum Value {
    /// `None`.
    None,
    /// `bool`.
    Bool(bool),
    /// `int` (that fits in 64 bits).
    Int(i64),
    /// `float`.
    Float(f64),
    /// `str`.
    Str(String),
    /// `bytes`.
    Bytes(Vec<u8>),
    /// `tuple`.
    Tuple(Vec<Value>),
    /// `list` (also sets).
    List(Vec<Value>),
    /// `dict` / `OrderedDict`, in insertion order.
    Dict(Vec<(Value, Value)>),
    /// A class or function reference `module.name`.
    Global(String, String),
    /// A storage reference from a persistent id: (dtype, key).
    Storage(Kind, String),
    /// A rebuilt tensor.
    Tensor(Tensor),
    /// Anything else: the callable that built it.
    Object(String),
}

impl Value {
    fn as_int(&self) -> Option<i64> {
        match self {
            Value::Int(i) => Some(*i),
            Value::Bool(b) => Some(*b as i64),
            _ => None,
        }
    }
    fn as_ints(&self) -> Option<Vec<i64>> {
        match self {
            Value::Tuple(v) | Value::List(v) => v.iter().map(Value::as_int).collect(),
            _ => None,
        }
    }
    /// The key of a dict entry when it is a string.
    pub fn as_str(&self) -> Option<&str> {
        match self {
            Value::Str(s) => Some(s),
            _ => None,
        }
    }
}

/// Where the storages live: the zip archive and its top-level folder name.
struct Storages<'a, R: Read + std::io::Seek> {
    zip: &'a mut zip::ZipArchive<R>,
    prefix: String,
    cache: HashMap<String, Tensor>,
}

impl<R: Read + std::io::Seek> Storages<'_, R> {
    fn get(&mut self, kind: Kind, key: &str) -> Result<Tensor, String> {
        if let Some(t) = self.cache.get(key) {
            return Ok(t.shallow_clone());
        }
        let name = format!("{}data/{key}", self.prefix);
        let mut file = self.zip.by_name(&name).map_err(|e| format!("storage {name}: {e}"))?;
        let mut bytes = Vec::with_capacity(file.size() as usize);
        file.read_to_end(&mut bytes).map_err(|e| format!("storage {name}: {e}"))?;
        let elem = kind.elt_size_in_bytes();
        if bytes.len() % elem != 0 {
            return Err(format!("storage {name}: {} bytes is not a multiple of {elem}", bytes.len()));
        }
        let t = Tensor::f_from_data_size(&bytes, &[(bytes.len() / elem) as i64], kind).map_err(|e| e.to_string())?;
        self.cache.insert(key.to_string(), t.shallow_clone());
        Ok(t)
    }
}

fn storage_kind(name: &str) -> Option<Kind> {
    Some(match name {
        "FloatStorage" => Kind::Float,
        "DoubleStorage" => Kind::Double,
        "HalfStorage" => Kind::Half,
        "BFloat16Storage" => Kind::BFloat16,
        "LongStorage" => Kind::Int64,
        "IntStorage" => Kind::Int,
        "ShortStorage" => Kind::Int16,
        "CharStorage" => Kind::Int8,
        "ByteStorage" => Kind::Uint8,
        "BoolStorage" => Kind::Bool,
        _ => return None,
    })
}

/// Read the object tree of a `torch.save` zip archive.
pub fn read_torch_zip<R: Read + std::io::Seek>(reader: R) -> Result<Value, String> {
    let mut zip = zip::ZipArchive::new(reader).map_err(|e| {
        format!("not a PyTorch zip archive ({e}); files saved with the legacy pre-1.6 format must be re-saved with torch.save")
    })?;
    let pkl = zip
        .file_names()
        .find(|n| n.ends_with("data.pkl") && n.matches('/').count() <= 1)
        .map(str::to_string)
        .ok_or("no data.pkl inside the archive")?;
    let prefix = pkl.trim_end_matches("data.pkl").to_string();
    let mut bytes = Vec::new();
    zip.by_name(&pkl).map_err(|e| e.to_string())?.read_to_end(&mut bytes).map_err(|e| e.to_string())?;
    let mut storages = Storages { zip: &mut zip, prefix, cache: HashMap::new() };
    Machine::new(&bytes).run(&mut storages)
}

/// The pickle virtual machine: a stack, mark positions and a memo.
struct Machine<'b> {
    data: &'b [u8],
    pos: usize,
    stack: Vec<Value>,
    marks: Vec<usize>,
    memo: HashMap<u32, Value>,
}

impl<'b> Machine<'b> {
    fn new(data: &'b [u8]) -> Self {
        Self { data, pos: 0, stack: Vec::new(), marks: Vec::new(), memo: HashMap::new() }
    }

    fn take(&mut self, n: usize) -> Result<&'b [u8], String> {
        let end = self.pos.checked_add(n).filter(|&e| e <= self.data.len()).ok_or("truncated pickle")?;
        let s = &self.data[self.pos..end];
        self.pos = end;
        Ok(s)
    }
    fn u8(&mut self) -> Result<u8, String> {
        Ok(self.take(1)?[0])
    }
    fn u16(&mut self) -> Result<u16, String> {
        Ok(u16::from_le_bytes(self.take(2)?.try_into().unwrap()))
    }
    fn u32(&mut self) -> Result<u32, String> {
        Ok(u32::from_le_bytes(self.take(4)?.try_into().unwrap()))
    }
    fn u64(&mut self) -> Result<u64, String> {
        Ok(u64::from_le_bytes(self.take(8)?.try_into().unwrap()))
    }
    fn line(&mut self) -> Result<String, String> {
        let rest = &self.data[self.pos..];
        let n = rest.iter().position(|&c| c == b'\n').ok_or("truncated pickle line")?;
        self.pos += n + 1;
        Ok(String::from_utf8_lossy(&rest[..n]).into_owned())
    }
    fn utf8(&mut self, n: usize) -> Result<Value, String> {
        Ok(Value::Str(String::from_utf8_lossy(self.take(n)?).into_owned()))
    }
    fn pop(&mut self) -> Result<Value, String> {
        self.stack.pop().ok_or_else(|| "pickle stack underflow".to_string())
    }
    fn pop_mark(&mut self) -> Result<Vec<Value>, String> {
        let m = self.marks.pop().ok_or("pickle MARK missing")?;
        if m > self.stack.len() {
            return Err("pickle MARK beyond stack".into());
        }
        Ok(self.stack.split_off(m))
    }
    fn top(&mut self) -> Result<&mut Value, String> {
        self.stack.last_mut().ok_or_else(|| "pickle stack underflow".to_string())
    }
    fn memo_get(&self, k: u32) -> Result<Value, String> {
        self.memo.get(&k).map(shallow).ok_or_else(|| format!("pickle memo key {k} missing"))
    }
    fn memo_put(&mut self, k: u32) -> Result<(), String> {
        let v = shallow(self.stack.last().ok_or("pickle stack underflow")?);
        self.memo.insert(k, v);
        Ok(())
    }

    fn run<R: Read + std::io::Seek>(mut self, st: &mut Storages<'_, R>) -> Result<Value, String> {
        loop {
            let op = self.u8()?;
            match op {
                0x80 => drop(self.u8()?),       // PROTO
                0x95 => drop(self.u64()?),      // FRAME
                b'.' => return self.pop(),      // STOP
                b'(' => self.marks.push(self.stack.len()),
                b'}' => self.stack.push(Value::Dict(Vec::new())),
                b']' | 0x8f => self.stack.push(Value::List(Vec::new())),
                b')' => self.stack.push(Value::Tuple(Vec::new())),
                b'N' => self.stack.push(Value::None),
                0x88 => self.stack.push(Value::Bool(true)),
                0x89 => self.stack.push(Value::Bool(false)),
                b'K' => { let v = self.u8()? as i64; self.stack.push(Value::Int(v)) }
                b'M' => { let v = self.u16()? as i64; self.stack.push(Value::Int(v)) }
                b'J' => { let v = self.u32()? as i32 as i64; self.stack.push(Value::Int(v)) }
                0x8a => { let n = self.u8()? as usize; let v = long(self.take(n)?); self.stack.push(v) }
                0x8b => { let n = self.u32()? as usize; let v = long(self.take(n)?); self.stack.push(v) }
                b'G' => { let v = f64::from_be_bytes(self.take(8)?.try_into().unwrap()); self.stack.push(Value::Float(v)) }
                b'I' | b'L' => { let l = self.line()?; self.stack.push(text_int(&l)) }
                b'F' => { let l = self.line()?; self.stack.push(Value::Float(l.trim().parse().map_err(|_| "bad FLOAT")?)) }
                b'X' => { let n = self.u32()? as usize; let v = self.utf8(n)?; self.stack.push(v) }
                0x8c => { let n = self.u8()? as usize; let v = self.utf8(n)?; self.stack.push(v) }
                0x8d => { let n = self.u64()? as usize; let v = self.utf8(n)?; self.stack.push(v) }
                b'T' => { let n = self.u32()? as usize; let v = self.utf8(n)?; self.stack.push(v) }
                b'U' => { let n = self.u8()? as usize; let v = self.utf8(n)?; self.stack.push(v) }
                b'V' | b'S' => { let l = self.line()?; self.stack.push(Value::Str(l.trim_matches(['\'', '"']).to_string())) }
                b'B' => { let n = self.u32()? as usize; let v = self.take(n)?.to_vec(); self.stack.push(Value::Bytes(v)) }
                b'C' => { let n = self.u8()? as usize; let v = self.take(n)?.to_vec(); self.stack.push(Value::Bytes(v)) }
                0x8e => { let n = self.u64()? as usize; let v = self.take(n)?.to_vec(); self.stack.push(Value::Bytes(v)) }
                b'q' => { let k = self.u8()? as u32; self.memo_put(k)? }
                b'r' => { let k = self.u32()?; self.memo_put(k)? }
                b'p' => { let k = self.line()?.trim().parse().map_err(|_| "bad PUT")?; self.memo_put(k)? }
                0x94 => { let k = self.memo.len() as u32; self.memo_put(k)? }
                b'h' => { let k = self.u8()? as u32; let v = self.memo_get(k)?; self.stack.push(v) }
                b'j' => { let k = self.u32()?; let v = self.memo_get(k)?; self.stack.push(v) }
                b'g' => { let k = self.line()?.trim().parse().map_err(|_| "bad GET")?; let v = self.memo_get(k)?; self.stack.push(v) }
                b'c' => { let m = self.line()?; let n = self.line()?; self.stack.push(Value::Global(m, n)) }
                0x93 => {
                    let n = self.pop()?; let m = self.pop()?;
                    let (Value::Str(m), Value::Str(n)) = (m, n) else { return Err("bad STACK_GLOBAL".into()) };
                    self.stack.push(Value::Global(m, n))
                }
                b't' => { let v = self.pop_mark()?; self.stack.push(Value::Tuple(v)) }
                b'l' => { let v = self.pop_mark()?; self.stack.push(Value::List(v)) }
                b'd' => { let v = self.pop_mark()?; self.stack.push(Value::Dict(pairs(v))) }
                0x85 => { let a = self.pop()?; self.stack.push(Value::Tuple(vec![a])) }
                0x86 => { let b = self.pop()?; let a = self.pop()?; self.stack.push(Value::Tuple(vec![a, b])) }
                0x87 => { let c = self.pop()?; let b = self.pop()?; let a = self.pop()?; self.stack.push(Value::Tuple(vec![a, b, c])) }
                b'0' => drop(self.pop()?),
                b'1' => drop(self.pop_mark()?),
                b'2' => { let v = shallow(self.top()?); self.stack.push(v) }
                b'a' => { let v = self.pop()?; extend(self.top()?, vec![v])? }
                b'e' | 0x90 => { let v = self.pop_mark()?; extend(self.top()?, v)? }
                b's' => { let v = self.pop()?; let k = self.pop()?; set_items(self.top()?, vec![k, v])? }
                b'u' => { let v = self.pop_mark()?; set_items(self.top()?, v)? }
                0x91 => { let v = self.pop_mark()?; self.stack.push(Value::List(v)) }
                b'Q' => { let pid = self.pop()?; self.stack.push(persistent(pid)?) }
                b'R' => { let args = self.pop()?; let f = self.pop()?; let v = reduce(f, args, st)?; self.stack.push(v) }
                0x81 => { let _args = self.pop()?; let cls = self.pop()?; self.stack.push(Value::Object(callable_name(&cls))) }
                0x92 => { let _kw = self.pop()?; let _args = self.pop()?; let cls = self.pop()?; self.stack.push(Value::Object(callable_name(&cls))) }
                b'b' => drop(self.pop()?), // BUILD: object state (e.g. OrderedDict._metadata) is not needed
                other => return Err(format!("unsupported pickle opcode 0x{other:02x} at byte {}", self.pos - 1)),
            }
        }
    }
}

/// Copy of a value for memo/DUP: tensors share storage; containers are rebuilt shallowly.
fn shallow(v: &Value) -> Value {
    match v {
        Value::None => Value::None,
        Value::Bool(b) => Value::Bool(*b),
        Value::Int(i) => Value::Int(*i),
        Value::Float(f) => Value::Float(*f),
        Value::Str(s) => Value::Str(s.clone()),
        Value::Bytes(b) => Value::Bytes(b.clone()),
        Value::Tuple(v) => Value::Tuple(v.iter().map(shallow).collect()),
        Value::List(v) => Value::List(v.iter().map(shallow).collect()),
        Value::Dict(v) => Value::Dict(v.iter().map(|(k, x)| (shallow(k), shallow(x))).collect()),
        Value::Global(m, n) => Value::Global(m.clone(), n.clone()),
        Value::Storage(k, s) => Value::Storage(*k, s.clone()),
        Value::Tensor(t) => Value::Tensor(t.shallow_clone()),
        Value::Object(s) => Value::Object(s.clone()),
    }
}

fn long(bytes: &[u8]) -> Value {
    if bytes.is_empty() {
        return Value::Int(0);
    }
    if bytes.len() > 8 {
        return Value::Object("long".into());
    }
    let neg = bytes[bytes.len() - 1] & 0x80 != 0;
    let mut buf = [if neg { 0xff } else { 0 }; 8];
    buf[..bytes.len()].copy_from_slice(bytes);
    Value::Int(i64::from_le_bytes(buf))
}

fn text_int(l: &str) -> Value {
    match l.trim().trim_end_matches('L') {
        "00" => Value::Bool(false),
        "01" => Value::Bool(true),
        s => s.parse().map(Value::Int).unwrap_or(Value::Object("int".into())),
    }
}

fn pairs(v: Vec<Value>) -> Vec<(Value, Value)> {
    let mut it = v.into_iter();
    let mut out = Vec::new();
    while let (Some(k), Some(x)) = (it.next(), it.next()) {
        out.push((k, x));
    }
    out
}

fn extend(target: &mut Value, items: Vec<Value>) -> Result<(), String> {
    match target {
        Value::List(l) => l.extend(items),
        Value::Object(_) => {} // appends to an opaque object are dropped
        _ => return Err("pickle APPEND to a non-list".into()),
    }
    Ok(())
}

fn set_items(target: &mut Value, items: Vec<Value>) -> Result<(), String> {
    match target {
        Value::Dict(d) => d.extend(pairs(items)),
        Value::Object(_) => {}
        _ => return Err("pickle SETITEM on a non-dict".into()),
    }
    Ok(())
}

fn callable_name(v: &Value) -> String {
    match v {
        Value::Global(m, n) => format!("{m}.{n}"),
        Value::Object(s) => s.clone(),
        _ => "<object>".into(),
    }
}

/// `('storage', <StorageType>, key, location, numel)` → a storage reference.
fn persistent(pid: Value) -> Result<Value, String> {
    let Value::Tuple(items) = pid else { return Err("persistent id is not a tuple".into()) };
    match items.as_slice() {
        [Value::Str(tag), Value::Global(_, ty), Value::Str(key), ..] if tag == "storage" => {
            let kind = storage_kind(ty).ok_or_else(|| format!("unsupported storage type {ty}"))?;
            Ok(Value::Storage(kind, key.clone()))
        }
        _ => Err("unsupported persistent id (expected a torch storage)".into()),
    }
}

fn reduce<R: Read + std::io::Seek>(f: Value, args: Value, st: &mut Storages<'_, R>) -> Result<Value, String> {
    let Value::Global(module, name) = &f else { return Ok(Value::Object(callable_name(&f))) };
    let Value::Tuple(mut args) = args else { return Ok(Value::Object(callable_name(&f))) };
    match (module.as_str(), name.as_str()) {
        ("torch._utils", "_rebuild_tensor_v2") | ("torch._utils", "_rebuild_tensor") => {
            let [storage, offset, size, stride, ..] = args.as_slice() else { return Err("short _rebuild_tensor args".into()) };
            let Value::Storage(kind, key) = storage else { return Err("_rebuild_tensor without a storage".into()) };
            let (offset, size, stride) = (
                offset.as_int().ok_or("bad storage offset")?,
                size.as_ints().ok_or("bad tensor size")?,
                stride.as_ints().ok_or("bad tensor stride")?,
            );
            if offset < 0 || size.iter().chain(&stride).any(|v| *v < 0) {
                return Err(format!("tensor of size {size:?}, stride {stride:?}, offset {offset} in storage {key}: negative sizes, strides or offsets are not supported (torch.save never writes them)"));
            }
            let flat = st.get(*kind, key)?;
            let numel: i64 = size.iter().product();
            let needed = if numel == 0 { 0 } else { offset + size.iter().zip(&stride).map(|(s, t)| (s - 1) * t).sum::<i64>() + 1 };
            if needed > flat.size()[0] {
                return Err(format!("tensor of size {size:?} reaches past its storage {key}"));
            }
            let t = flat.f_as_strided(size.as_slice(), stride.as_slice(), offset).map_err(|e| crate::error::torch_text(&e))?;
            // a stride-0 view may stand for more elements than memory holds: an error, not a panic
            Ok(Value::Tensor(t.f_contiguous().map_err(|e| format!("tensor of size {size:?}: {}", crate::error::torch_text(&e)))?))
        }
        ("torch._utils", "_rebuild_parameter") | ("torch._utils", "_rebuild_parameter_with_state") if !args.is_empty() => {
            Ok(args.swap_remove(0))
        }
        ("collections", "OrderedDict") => Ok(Value::Dict(Vec::new())),
        ("builtins", "set") | ("builtins", "frozenset") | ("builtins", "list") => Ok(Value::List(Vec::new())),
        _ => Ok(Value::Object(format!("{module}.{name}"))),
    }
}
