//! The document tree the calibration dialects share, and the hand parser of the YAML subset
//! that OpenCV's FileStorage and ROS `camera_info` files use: block mappings by indentation,
//! `key: scalar`, flow sequences `[a, b, ...]` over several lines, block sequences `- a`,
//! `%YAML:1.0` / `---` headers and `!!opencv-matrix` tags (skipped; strict YAML parsers reject
//! OpenCV's header, which is why this is hand-written).

/// A value: a scalar (an XML element's text is one too), a sequence or a mapping in file order.
#[derive(Debug, Clone, PartialEq)]
pub enum Node {
    /// Text (numbers separated by whitespace count as a list in [`Node::numbers`]).
    Scalar(String),
    /// A sequence of scalars.
    Seq(Vec<String>),
    /// Keys and values.
    Map(Vec<(String, Node)>),
}

impl Node {
    /// The value of `key` in a mapping.
    pub fn get(&self, key: &str) -> Option<&Node> {
        match self {
            Node::Map(items) => items.iter().find(|(k, _)| k == key).map(|(_, v)| v),
            _ => None,
        }
    }

    /// The numbers of a scalar (whitespace-separated) or a sequence; the error names `key`.
    pub fn numbers(&self, key: &str) -> Result<Vec<f64>, String> {
        let words: Vec<&str> = match self {
            Node::Scalar(s) => s.split_whitespace().collect(),
            Node::Seq(v) => v.iter().map(String::as_str).collect(),
            Node::Map(_) => return Err(format!("key {key}: expected numbers, found a mapping")),
        };
        words.iter().map(|w| w.trim().parse::<f64>().map_err(|_| format!("key {key}: {w:?} is not a number"))).collect()
    }
}

/// One logical line: indentation and text (flow sequences joined, comments dropped).
struct Line {
    indent: usize,
    text: String,
    number: usize,
}

fn strip_comment(line: &str) -> &str {
    match line.find(" #") {
        Some(i) => &line[..i],
        None if line.trim_start().starts_with('#') => "",
        None => line,
    }
}

/// The logical lines of `text`: headers, blanks and comments dropped, `[` … `]` joined.
fn lines(text: &str) -> Result<Vec<Line>, String> {
    let mut out: Vec<Line> = Vec::new();
    let mut open = false;
    for (i, raw) in text.lines().enumerate() {
        let line = strip_comment(raw).trim_end();
        let t = line.trim_start();
        if open {
            let last = out.last_mut().expect("an open sequence has a line");
            last.text.push(' ');
            last.text.push_str(t);
            open = !t.contains(']');
            continue;
        }
        if t.is_empty() || t.starts_with('%') || t == "---" || t == "..." {
            continue;
        }
        open = t.contains('[') && !t.contains(']');
        out.push(Line { indent: line.len() - t.len(), text: t.to_string(), number: i + 1 });
    }
    if open {
        return Err("a flow sequence '[' is never closed with ']'".into());
    }
    Ok(out)
}

fn unquote(s: &str) -> String {
    let s = s.trim();
    let quoted = s.len() >= 2 && ((s.starts_with('"') && s.ends_with('"')) || (s.starts_with('\'') && s.ends_with('\'')));
    if quoted { s[1..s.len() - 1].to_string() } else { s.to_string() }
}

/// A scalar or a flow sequence.
fn inline_value(v: &str) -> Node {
    let v = v.trim();
    match v.strip_prefix('[').and_then(|r| r.strip_suffix(']')) {
        Some(inner) => Node::Seq(inner.split(',').map(unquote).filter(|s| !s.is_empty()).collect()),
        None => Node::Scalar(unquote(v)),
    }
}

/// A block mapping whose keys sit at `indent`, from `lines[*pos]` on.
fn mapping(lines: &[Line], pos: &mut usize, indent: usize) -> Result<Node, String> {
    let mut items = Vec::new();
    while *pos < lines.len() && lines[*pos].indent >= indent {
        let line = &lines[*pos];
        if line.indent > indent {
            return Err(format!("line {}: unexpected indentation", line.number));
        }
        let (key, rest) = line.text.split_once(':').ok_or_else(|| format!("line {}: expected `key: value`, got {:?}", line.number, line.text))?;
        let rest = rest.trim();
        *pos += 1;
        let nested = *pos < lines.len() && lines[*pos].indent > indent;
        let value = if rest.is_empty() || rest.starts_with("!!") {
            if !nested {
                Node::Scalar(String::new())
            } else if lines[*pos].text.starts_with('-') {
                block_sequence(lines, pos, lines[*pos].indent)
            } else {
                mapping(lines, pos, lines[*pos].indent)?
            }
        } else {
            inline_value(rest)
        };
        items.push((unquote(key), value));
    }
    Ok(Node::Map(items))
}

/// A block sequence `- a` of scalars at `indent`.
fn block_sequence(lines: &[Line], pos: &mut usize, indent: usize) -> Node {
    let mut items = Vec::new();
    while *pos < lines.len() && lines[*pos].indent == indent && lines[*pos].text.starts_with('-') {
        items.push(unquote(&lines[*pos].text[1..]));
        *pos += 1;
    }
    Node::Seq(items)
}

/// Parse the YAML subset of OpenCV FileStorage and ROS `camera_info` files.
pub fn parse_yaml(text: &str) -> Result<Node, String> {
    let lines = lines(text)?;
    let mut pos = 0;
    let indent = lines.first().map_or(0, |l| l.indent);
    let root = mapping(&lines, &mut pos, indent)?;
    match lines.get(pos) {
        Some(l) => Err(format!("line {}: unexpected text {:?}", l.number, l.text)),
        None => Ok(root),
    }
}

/// Parse an OpenCV FileStorage XML file (`<opencv_storage>` with one element per key; an
/// element with child elements is a mapping, else its text is a scalar).
pub fn parse_xml(text: &str) -> Result<Node, String> {
    let mut rest = skip_misc(text);
    let (name, node, after) = element(rest, 0)?;
    rest = skip_misc(after);
    if !rest.is_empty() {
        return Err(format!("text after the closing </{name}>"));
    }
    if name != "opencv_storage" {
        return Err(format!("root element <{name}>: expected <opencv_storage> (an OpenCV FileStorage XML file)"));
    }
    Ok(node)
}

/// Skip whitespace, `<?…?>` declarations and `<!--…-->` comments.
fn skip_misc(mut s: &str) -> &str {
    loop {
        s = s.trim_start();
        let end = if s.starts_with("<?") {
            s.find("?>").map(|i| i + 2)
        } else if s.starts_with("<!--") {
            s.find("-->").map(|i| i + 3)
        } else {
            None
        };
        match end {
            Some(e) => s = &s[e..],
            None => return s,
        }
    }
}

/// Elements nest at most this deep (FileStorage files nest 2 or 3 levels).
const MAX_DEPTH: usize = 32;

/// One element at the start of `s` (at nesting `depth`): its name, value and the text after it.
fn element(s: &str, depth: usize) -> Result<(String, Node, &str), String> {
    if depth > MAX_DEPTH {
        return Err(format!("elements nest more than {MAX_DEPTH} levels deep"));
    }
    let s = s.strip_prefix('<').ok_or_else(|| format!("expected an element, found {:?}", s.chars().take(20).collect::<String>()))?;
    let close = s.find('>').ok_or("an element's start tag is never closed with '>'")?;
    let tag = &s[..close];
    let name = tag.split_whitespace().next().unwrap_or("").trim_end_matches('/').to_string();
    if name.is_empty() {
        return Err("an element without a name".into());
    }
    let mut body = &s[close + 1..];
    if tag.ends_with('/') {
        return Ok((name, Node::Scalar(String::new()), body));
    }
    let mut children = Vec::new();
    loop {
        let b = skip_misc(body);
        if let Some(after) = b.strip_prefix(&format!("</{name}>")) {
            return Ok((name, if children.is_empty() { Node::Scalar(String::new()) } else { Node::Map(children) }, after));
        }
        if b.starts_with('<') && !b.starts_with("</") {
            let (k, v, after) = element(b, depth + 1)?;
            children.push((k, v));
            body = after;
            continue;
        }
        if !children.is_empty() {
            return Err(format!("<{name}>: text mixed with elements"));
        }
        let end = body.find(&format!("</{name}>")).ok_or_else(|| format!("<{name}> is never closed with </{name}>"))?;
        return Ok((name.clone(), Node::Scalar(body[..end].trim().to_string()), &body[end + name.len() + 3..]));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_the_opencv_dialect_and_ros_files() {
        let text = "%YAML:1.0\n---\nK1: !!opencv-matrix\n   rows: 2\n   cols: 2\n   dt: d\n   data: [ 1., 2.,\n       3., 4. ]\nimageSize: [ 640, 480 ]\nname: \"left\" # a comment\nlist:\n  - 1\n  - 2\n";
        let n = parse_yaml(text).unwrap();
        assert_eq!(n.get("K1").unwrap().get("data").unwrap().numbers("d").unwrap(), vec![1.0, 2.0, 3.0, 4.0]);
        assert_eq!(n.get("imageSize").unwrap().numbers("s").unwrap(), vec![640.0, 480.0]);
        assert_eq!(n.get("name"), Some(&Node::Scalar("left".into())));
        assert_eq!(n.get("list").unwrap().numbers("l").unwrap(), vec![1.0, 2.0]);
        assert!(parse_yaml("a: [1, 2\nb: 3\n").is_err());
    }

    #[test]
    fn parses_opencv_xml() {
        let text = "<?xml version=\"1.0\"?>\n<opencv_storage>\n<T type_id=\"opencv-matrix\">\n  <rows>3</rows>\n  <cols>1</cols>\n  <dt>d</dt>\n  <data>\n    -1. 0. 0.</data></T>\n<imageSize>\n  64 48</imageSize>\n</opencv_storage>\n";
        let n = parse_xml(text).unwrap();
        assert_eq!(n.get("T").unwrap().get("data").unwrap().numbers("T").unwrap(), vec![-1.0, 0.0, 0.0]);
        assert_eq!(n.get("imageSize").unwrap().numbers("s").unwrap(), vec![64.0, 48.0]);
        assert!(parse_xml("<opencv_storage><T>1</opencv_storage>").is_err());
    }
}
