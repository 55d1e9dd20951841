//! PASCAL VOC folders and the devkit's detection results files.
//!
//! A VOC folder holds `Annotations/<id>.xml` (one `<annotation>` per image: `<filename>`,
//! `<size>` and `<object>`s with `<name>`, `<bndbox>`, `<difficult>`, `<truncated>`),
//! `JPEGImages/<filename>` (JPEG in VOC itself, PNG or JPEG from `vservo sim dataset`: the
//! image is found by the XML's `<filename>`) and `ImageSets/Main/<split>.txt` (one id a line).
//! XML is read with `quick-xml`; a missing or malformed file is an [`Error`] naming the file and
//! line, never a panic.
//!
//! Coordinates: VOC's `bndbox` holds 1-based inclusive pixel indices, so a box covering the
//! top-left pixel only is `xmin = ymin = xmax = ymax = 1`. They are converted once, here, to the
//! crate's continuous corners `[x0, y0, x1, y1] = [xmin − 1, ymin − 1, xmax, ymax]` (pixel
//! edges, width `x1 − x0 = xmax − xmin + 1`), the coordinates DETR predicts
//! ([`from_devkit`], [`to_devkit`]; both exact on integers and halves). [`Object::bndbox`] keeps
//! the file's own numbers for the devkit metric ([`crate::eval`]).
//!
//! Devkit results files (`comp4_det_<split>_<class>.txt`, one detection a line:
//! `image_id score xmin ymin xmax ymax`, the same 1-based inclusive convention) are read by
//! [`read_detections`] and written by [`write_detections`], so any detector's output can be
//! evaluated by `vservo detect eval --detections DIR`.

use crate::error::{Error, Result};
use crate::eval::{
    Detection, EvalConfig, EvalReport, GroundTruth, evaluate, plot_ap, plot_f1, plot_pr_curves,
    table,
};
use quick_xml::events::Event;
use std::collections::BTreeSet;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// One annotated object of an image.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Object {
    /// Class name (`<name>`, trimmed).
    pub name: String,
    /// `[xmin, ymin, xmax, ymax]` as written in the file: 1-based inclusive pixel indices.
    pub bndbox: [f64; 4],
    /// `[x0, y0, x1, y1]` continuous pixel corners (`[xmin − 1, ymin − 1, xmax, ymax]`).
    pub bbox: [f64; 4],
    /// `<difficult>1</difficult>`: ignored by the metric (neither TP nor FP).
    pub difficult: bool,
    /// `<truncated>1</truncated>`.
    pub truncated: bool,
}

/// One image's annotation file.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Annotation {
    /// Image id: the file stem of `Annotations/<id>.xml`.
    pub id: String,
    /// `<filename>`: the image file name inside `JPEGImages/`.
    pub filename: String,
    /// `<size><width>`, pixels.
    pub width: u32,
    /// `<size><height>`, pixels.
    pub height: u32,
    /// The objects, in file order.
    pub objects: Vec<Object>,
}

/// `[xmin, ymin, xmax, ymax]` (1-based inclusive) → `[x0, y0, x1, y1]` (continuous corners).
#[must_use]
pub fn from_devkit(b: [f64; 4]) -> [f64; 4] {
    [b[0] - 1.0, b[1] - 1.0, b[2], b[3]]
}

/// `[x0, y0, x1, y1]` (continuous corners) → `[xmin, ymin, xmax, ymax]` (1-based inclusive), as
/// detectron2's VOC evaluator writes predictions.
#[must_use]
pub fn to_devkit(b: [f64; 4]) -> [f64; 4] {
    [b[0] + 1.0, b[1] + 1.0, b[2], b[3]]
}

/// A minimal XML element tree: enough for VOC annotations.
#[derive(Debug, Default)]
struct Node {
    name: String,
    text: String,
    line: usize,
    children: Vec<Node>,
}

impl Node {
    fn child(&self, name: &str) -> Option<&Node> {
        self.children.iter().find(|c| c.name == name)
    }
}

fn line_of(text: &str, pos: u64) -> usize {
    let pos = usize::try_from(pos).unwrap_or(usize::MAX).min(text.len());
    text.as_bytes()[..pos]
        .iter()
        .filter(|&&b| b == b'\n')
        .count()
        + 1
}

fn parse_tree(xml: &str, path: &Path) -> Result<Node> {
    let err = |line: usize, msg: String| Error::Parse {
        path: path.to_path_buf(),
        line,
        msg,
    };
    let mut reader = quick_xml::Reader::from_str(xml);
    let mut stack: Vec<Node> = Vec::new();
    let mut root: Option<Node> = None;
    loop {
        let pos = reader.buffer_position();
        let event = reader.read_event().map_err(|e| {
            err(
                line_of(xml, reader.error_position()),
                format!("malformed XML: {e}"),
            )
        })?;
        let text_err = |e: quick_xml::encoding::EncodingError| {
            err(line_of(xml, pos), format!("undecodable text: {e}"))
        };
        match event {
            Event::Start(e) => stack.push(Node {
                name: String::from_utf8_lossy(e.local_name().as_ref()).into_owned(),
                line: line_of(xml, pos),
                ..Node::default()
            }),
            Event::Empty(e) => {
                let node = Node {
                    name: String::from_utf8_lossy(e.local_name().as_ref()).into_owned(),
                    line: line_of(xml, pos),
                    ..Node::default()
                };
                match stack.last_mut() {
                    Some(parent) => parent.children.push(node),
                    None => root = root.or(Some(node)),
                }
            }
            Event::End(_) => {
                let Some(node) = stack.pop() else {
                    return Err(err(line_of(xml, pos), "unbalanced closing tag".into()));
                };
                match stack.last_mut() {
                    Some(parent) => parent.children.push(node),
                    None => root = root.or(Some(node)),
                }
            }
            Event::Text(t) => {
                if let Some(n) = stack.last_mut() {
                    n.text.push_str(&t.xml_content().map_err(text_err)?);
                }
            }
            Event::CData(t) => {
                if let Some(n) = stack.last_mut() {
                    n.text.push_str(&t.decode().map_err(text_err)?);
                }
            }
            Event::GeneralRef(r) => {
                let name = r.decode().map_err(text_err)?.into_owned();
                let c = match name.as_str() {
                    "amp" => Some('&'),
                    "lt" => Some('<'),
                    "gt" => Some('>'),
                    "quot" => Some('"'),
                    "apos" => Some('\''),
                    _ => r.resolve_char_ref().ok().flatten(),
                };
                let Some(c) = c else {
                    return Err(err(line_of(xml, pos), format!("unknown entity &{name};")));
                };
                if let Some(n) = stack.last_mut() {
                    n.text.push(c);
                }
            }
            Event::Eof => break,
            Event::Comment(_) | Event::Decl(_) | Event::PI(_) | Event::DocType(_) => {}
        }
    }
    if let Some(open) = stack.last() {
        return Err(err(open.line, format!("<{}> is never closed", open.name)));
    }
    root.ok_or_else(|| err(1, "no XML element".into()))
}

fn required<'a>(node: &'a Node, name: &str, path: &Path) -> Result<&'a Node> {
    node.child(name).ok_or_else(|| Error::Parse {
        path: path.to_path_buf(),
        line: node.line,
        msg: format!("<{}> has no <{name}>", node.name),
    })
}

fn number(node: &Node, path: &Path) -> Result<f64> {
    let t = node.text.trim();
    t.parse::<f64>()
        .ok()
        .filter(|v| v.is_finite())
        .ok_or_else(|| Error::Parse {
            path: path.to_path_buf(),
            line: node.line,
            msg: format!("<{}> is not a finite number: {t:?}", node.name),
        })
}

fn flag(node: &Node, name: &str, path: &Path) -> Result<bool> {
    match node.child(name) {
        None => Ok(false),
        Some(n) => match n.text.trim() {
            "" | "0" => Ok(false),
            "1" => Ok(true),
            t => Err(Error::Parse {
                path: path.to_path_buf(),
                line: n.line,
                msg: format!("<{name}> must be 0 or 1, not {t:?}"),
            }),
        },
    }
}

/// Parses the text of one annotation file; `path` names it in errors and gives the id.
///
/// # Errors
/// [`Error::Parse`] with the line for malformed XML, a missing element, a non-numeric
/// coordinate or size, or an inverted box (`xmin > xmax` or `ymin > ymax`).
pub fn parse_annotation(xml: &str, path: &Path) -> Result<Annotation> {
    let root = parse_tree(xml, path)?;
    let perr = |line: usize, msg: String| Error::Parse {
        path: path.to_path_buf(),
        line,
        msg,
    };
    if root.name != "annotation" {
        return Err(perr(
            root.line,
            format!("root element is <{}>, not <annotation>", root.name),
        ));
    }
    let id = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let filename = match root.child("filename") {
        Some(f) if !f.text.trim().is_empty() => f.text.trim().to_string(),
        _ => format!("{id}.jpg"),
    };
    let size = required(&root, "size", path)?;
    let dim = |name: &str| -> Result<u32> {
        let n = required(size, name, path)?;
        let v = number(n, path)?;
        if v < 1.0 || v.fract() != 0.0 || v > f64::from(u32::MAX) {
            return Err(perr(
                n.line,
                format!("<{name}> must be a positive integer, not {v}"),
            ));
        }
        Ok(v as u32)
    };
    let (width, height) = (dim("width")?, dim("height")?);
    let mut objects = Vec::new();
    for o in root.children.iter().filter(|c| c.name == "object") {
        let name = required(o, "name", path)?.text.trim().to_string();
        if name.is_empty() {
            return Err(perr(o.line, "<object> has an empty <name>".into()));
        }
        let bb = required(o, "bndbox", path)?;
        let mut bndbox = [0.0; 4];
        for (k, tag) in ["xmin", "ymin", "xmax", "ymax"].iter().enumerate() {
            bndbox[k] = number(required(bb, tag, path)?, path)?;
        }
        if bndbox[0] > bndbox[2] || bndbox[1] > bndbox[3] {
            return Err(perr(
                bb.line,
                format!("inverted <bndbox> of {name:?}: {bndbox:?} (xmin ≤ xmax, ymin ≤ ymax)"),
            ));
        }
        objects.push(Object {
            bbox: from_devkit(bndbox),
            bndbox,
            difficult: flag(o, "difficult", path)?,
            truncated: flag(o, "truncated", path)?,
            name,
        });
    }
    Ok(Annotation {
        id,
        filename,
        width,
        height,
        objects,
    })
}

/// Reads and parses one annotation file.
///
/// # Errors
/// [`Error::Io`] naming the file when it cannot be read; otherwise as [`parse_annotation`].
pub fn read_annotation(path: &Path) -> Result<Annotation> {
    let xml = std::fs::read_to_string(path).map_err(Error::io(path))?;
    parse_annotation(&xml, path)
}

/// Reads `ImageSets/Main/<split>.txt` under `root`: the first token of every non-empty line.
///
/// # Errors
/// [`Error::Io`] naming the file; [`Error::Parse`] for an empty set or a repeated id.
pub fn read_image_set(root: &Path, split: &str) -> Result<Vec<String>> {
    let path = root
        .join("ImageSets")
        .join("Main")
        .join(format!("{split}.txt"));
    let text = std::fs::read_to_string(&path).map_err(Error::io(&path))?;
    let mut ids = Vec::new();
    let mut seen = BTreeSet::new();
    for (k, line) in text.lines().enumerate() {
        let Some(id) = line.split_whitespace().next() else {
            continue;
        };
        if !seen.insert(id.to_string()) {
            return Err(Error::Parse {
                path: path.clone(),
                line: k + 1,
                msg: format!("image id {id:?} is listed twice"),
            });
        }
        ids.push(id.to_string());
    }
    if ids.is_empty() {
        return Err(Error::Parse {
            path,
            line: 0,
            msg: "the image set lists no image".into(),
        });
    }
    Ok(ids)
}

/// One split of a VOC folder: its image ids and their annotations, in image-set order.
#[derive(Debug, Clone)]
pub struct VocSplit {
    /// The VOC folder.
    pub root: PathBuf,
    /// Split name (`train`, `val`, `test`, `trainval`, …).
    pub split: String,
    /// The annotations, one per listed image, in image-set order.
    pub annotations: Vec<Annotation>,
}

impl VocSplit {
    /// Reads `ImageSets/Main/<split>.txt` and every listed `Annotations/<id>.xml`.
    ///
    /// # Errors
    /// The first unreadable or malformed file, by name.
    pub fn load(root: &Path, split: &str) -> Result<Self> {
        let ids = read_image_set(root, split)?;
        let dir = root.join("Annotations");
        let annotations = ids
            .iter()
            .map(|id| read_annotation(&dir.join(format!("{id}.xml"))))
            .collect::<Result<Vec<_>>>()?;
        Ok(Self {
            root: root.to_path_buf(),
            split: split.to_string(),
            annotations,
        })
    }

    /// Image ids, in image-set order.
    #[must_use]
    pub fn ids(&self) -> Vec<String> {
        self.annotations.iter().map(|a| a.id.clone()).collect()
    }

    /// The class names that occur in the split, sorted.
    #[must_use]
    pub fn classes(&self) -> Vec<String> {
        let set: BTreeSet<&str> = self
            .annotations
            .iter()
            .flat_map(|a| a.objects.iter().map(|o| o.name.as_str()))
            .collect();
        set.into_iter().map(str::to_string).collect()
    }

    /// The image file of `ann`: `JPEGImages/<filename>`; when that does not exist,
    /// `JPEGImages/<id>.jpg`, then `<id>.png`.
    ///
    /// # Errors
    /// [`Error::Io`] (not found) naming the `<filename>` path when none exists.
    pub fn image_path(&self, ann: &Annotation) -> Result<PathBuf> {
        let dir = self.root.join("JPEGImages");
        let first = dir.join(&ann.filename);
        let candidates = [
            first.clone(),
            dir.join(format!("{}.jpg", ann.id)),
            dir.join(format!("{}.png", ann.id)),
        ];
        candidates
            .into_iter()
            .find(|p| p.is_file())
            .ok_or_else(|| Error::Io {
                path: first,
                source: std::io::Error::new(
                    std::io::ErrorKind::NotFound,
                    format!(
                        "image of {} not found (also tried {}.jpg and .png)",
                        ann.id, ann.id
                    ),
                ),
            })
    }

    /// The ground truth for the devkit metric, in the file's own coordinates.
    #[must_use]
    pub fn ground_truth(&self) -> Vec<GroundTruth> {
        self.annotations
            .iter()
            .flat_map(|a| {
                a.objects.iter().map(|o| GroundTruth {
                    image: a.id.clone(),
                    class: o.name.clone(),
                    bbox: o.bndbox,
                    difficult: o.difficult,
                })
            })
            .collect()
    }
}

/// The file name of one class's results: `comp4_det_<split>_<class>.txt`.
#[must_use]
pub fn results_file_name(split: &str, class: &str) -> String {
    format!("comp4_det_{split}_{class}.txt")
}

/// Reads every `comp4_det_<split>_<class>.txt` in `dir`. Returns the detections (boxes as in
/// the files: 1-based inclusive) and the classes that had a file, sorted.
///
/// # Errors
/// [`Error::Io`] for an unreadable folder or file; [`Error::Parse`] with file and line for a
/// line that is not `image_id score xmin ymin xmax ymax` with finite numbers.
pub fn read_detections(dir: &Path, split: &str) -> Result<(Vec<Detection>, Vec<String>)> {
    let prefix = format!("comp4_det_{split}_");
    let mut files = Vec::new();
    for entry in std::fs::read_dir(dir).map_err(Error::io(dir))? {
        let entry = entry.map_err(Error::io(dir))?;
        let name = entry.file_name().to_string_lossy().into_owned();
        if let Some(class) = name
            .strip_prefix(&prefix)
            .and_then(|s| s.strip_suffix(".txt"))
            .filter(|c| !c.is_empty())
        {
            files.push((class.to_string(), entry.path()));
        }
    }
    files.sort();
    let mut dets = Vec::new();
    for (class, path) in &files {
        let text = std::fs::read_to_string(path).map_err(Error::io(path))?;
        for (k, line) in text.lines().enumerate() {
            let f: Vec<&str> = line.split_whitespace().collect();
            if f.is_empty() {
                continue;
            }
            let perr = |msg: String| Error::Parse {
                path: path.clone(),
                line: k + 1,
                msg,
            };
            if f.len() != 6 {
                return Err(perr(format!(
                    "expected 6 fields `image_id score xmin ymin xmax ymax`, found {}",
                    f.len()
                )));
            }
            let mut v = [0.0; 5];
            for (slot, s) in v.iter_mut().zip(&f[1..]) {
                *slot = s
                    .parse::<f64>()
                    .ok()
                    .filter(|x| x.is_finite())
                    .ok_or_else(|| perr(format!("{s:?} is not a finite number")))?;
            }
            dets.push(Detection {
                image: f[0].to_string(),
                class: class.clone(),
                score: v[0],
                bbox: [v[1], v[2], v[3], v[4]],
            });
        }
    }
    Ok((dets, files.into_iter().map(|(c, _)| c).collect()))
}

/// One detection to write: image id, class, score and continuous corners `[x0, y0, x1, y1]`
/// in pixels of the original image (what a detector predicts).
#[derive(Debug, Clone, PartialEq)]
pub struct ImageDetection {
    /// Image id (as in the image set).
    pub image: String,
    /// Class name.
    pub class: String,
    /// Confidence.
    pub score: f64,
    /// `[x0, y0, x1, y1]` continuous pixel corners.
    pub bbox: [f64; 4],
}

/// Writes detections in the devkit results format: one `comp4_det_<split>_<class>.txt` per
/// class of `classes` (empty when the class has no detection), lines `image_id score xmin ymin
/// xmax ymax` with `[xmin, ymin, xmax, ymax] = to_devkit(bbox)`, every number printed so it
/// reads back exactly. Files are written atomically. Returns the written paths.
///
/// # Errors
/// [`Error::Invalid`] for a detection whose class is not in `classes`, an id with whitespace,
/// or a non-finite number; [`Error::Io`] when a file cannot be written.
pub fn write_detections(
    dir: &Path,
    split: &str,
    classes: &[String],
    dets: &[ImageDetection],
) -> Result<Vec<PathBuf>> {
    let mut texts = vec![String::new(); classes.len()];
    for d in dets {
        let Some(k) = classes.iter().position(|c| *c == d.class) else {
            return Err(Error::Invalid {
                what: format!("class of a detection in image {}", d.image),
                value: d.class.clone(),
                expected: format!("one of {classes:?}"),
            });
        };
        if d.image.is_empty() || d.image.contains(char::is_whitespace) {
            return Err(Error::Invalid {
                what: "image id".into(),
                value: format!("{:?}", d.image),
                expected: "non-empty, without whitespace".into(),
            });
        }
        if !(d.score.is_finite() && d.bbox.iter().all(|x| x.is_finite())) {
            return Err(Error::Invalid {
                what: format!("detection in image {}", d.image),
                value: format!("score {} box {:?}", d.score, d.bbox),
                expected: "finite numbers".into(),
            });
        }
        let b = to_devkit(d.bbox);
        let _ = writeln!(
            texts[k],
            "{} {} {} {} {} {}",
            d.image, d.score, b[0], b[1], b[2], b[3]
        );
    }
    let mut paths = Vec::with_capacity(classes.len());
    for (class, text) in classes.iter().zip(&texts) {
        let path = dir.join(results_file_name(split, class));
        vservo_io::write_atomic(&path, text.as_bytes())?;
        paths.push(path);
    }
    Ok(paths)
}

/// Something that detects objects in an image file, for [`evaluate_voc`]: boxes are continuous
/// corners `[x0, y0, x1, y1]` in pixels of the image (the `image` field is filled in by the
/// caller). DETR implements it with all queries kept (threshold 0), as mAP needs.
pub trait Detector {
    /// Detections in the image at `path`.
    ///
    /// # Errors
    /// Whatever reading the image or running the model reports.
    fn detect_file(&self, path: &Path) -> Result<Vec<ImageDetection>>;
}

impl Detector for crate::Detr {
    /// Decodes the image (PNG or JPEG) and runs DETR with every query kept.
    fn detect_file(&self, path: &Path) -> Result<Vec<ImageDetection>> {
        let img = image::open(path)
            .map_err(|e| Error::Image {
                what: path.display().to_string(),
                msg: e.to_string(),
            })?
            .to_rgb8();
        let (w, h) = (img.width() as usize, img.height() as usize);
        Ok(self
            .detect(img.as_raw(), w, h, 0.0)?
            .into_iter()
            .map(|d| ImageDetection {
                image: String::new(),
                class: d.class_name,
                score: f64::from(d.score),
                bbox: d.box_xyxy.map(f64::from),
            })
            .collect())
    }
}

/// Where [`evaluate_voc`] gets its detections.
pub enum DetectionSource<'a> {
    /// A folder of devkit results files `comp4_det_<split>_<class>.txt` (only `Annotations/`
    /// and `ImageSets/` of the VOC folder are read).
    ResultsDir(&'a Path),
    /// A detector run on every image of the split (`JPEGImages/` is read).
    Detector(&'a dyn Detector),
}

/// The outcome of [`evaluate_voc`].
#[derive(Debug, Clone)]
pub struct VocEvaluation {
    /// The metric.
    pub report: EvalReport,
    /// Classes with ground truth but no results file (evaluated as no detections).
    pub missing_results: Vec<String>,
    /// Files written under the output folder.
    pub written: Vec<std::path::PathBuf>,
}

/// Evaluates detections on split `split` of the VOC folder `root` with the devkit metric.
/// With `out`, writes there `eval.json` (the summary plus per-class PR curves), `eval.md` (the
/// table), the figures `pr_curves.png` (the paper's Fig. 21), `ap.png` (Fig. 22) and `f1.png`
/// (Fig. 23), and, for a detector, its detections as devkit results files under `results/` (so
/// they can be evaluated again with [`DetectionSource::ResultsDir`]).
/// `progress(done, total)` is called after each image a detector processes.
///
/// # Errors
/// A missing or malformed annotation, image set, image or results file, by name; a detection
/// on an image outside the split; a failed write.
pub fn evaluate_voc(
    root: &Path,
    split: &str,
    source: &DetectionSource<'_>,
    cfg: &EvalConfig,
    out: Option<&Path>,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<VocEvaluation> {
    cfg.validate()?;
    let data = VocSplit::load(root, split)?;
    let gt = data.ground_truth();
    let ids = data.ids();
    let mut written = Vec::new();
    let (detections, with_file) = match source {
        DetectionSource::ResultsDir(dir) => read_detections(dir, split)?,
        DetectionSource::Detector(det) => {
            let mut all = Vec::new();
            for (k, ann) in data.annotations.iter().enumerate() {
                let path = data.image_path(ann)?;
                for mut d in det.detect_file(&path)? {
                    d.image.clone_from(&ann.id);
                    all.push(d);
                }
                progress(k + 1, data.annotations.len());
            }
            let mut classes = data.classes();
            for d in &all {
                if !classes.contains(&d.class) {
                    classes.push(d.class.clone());
                }
            }
            classes.sort();
            if let Some(out) = out {
                written.extend(write_detections(
                    &out.join("results"),
                    split,
                    &classes,
                    &all,
                )?);
            }
            let dets = all
                .iter()
                .map(|d| Detection {
                    image: d.image.clone(),
                    class: d.class.clone(),
                    score: d.score,
                    bbox: to_devkit(d.bbox),
                })
                .collect();
            (dets, classes)
        }
    };
    let report = evaluate(&ids, &gt, &detections, cfg)?;
    let missing_results = report
        .classes
        .iter()
        .filter(|c| c.npos > 0 && !with_file.contains(&c.name))
        .map(|c| c.name.clone())
        .collect();
    if let Some(out) = out {
        let mut json = report.summary_json();
        json["pr_curves"] = report
            .classes
            .iter()
            .map(|c| {
                (
                    c.name.clone(),
                    serde_json::json!({"score": c.scores, "precision": c.precision, "recall": c.recall}),
                )
            })
            .collect::<serde_json::Map<_, _>>()
            .into();
        let text = serde_json::to_string_pretty(&json).map_err(|e| Error::Invalid {
            what: "evaluation report".into(),
            value: e.to_string(),
            expected: "serialisable to JSON".into(),
        })?;
        let p = out.join("eval.json");
        vservo_io::write_atomic(&p, text.as_bytes())?;
        written.push(p);
        let p = out.join("eval.md");
        vservo_io::write_atomic(&p, table(&report).as_bytes())?;
        written.push(p);
        if report.classes.iter().any(|c| c.npos > 0) {
            let p = out.join("pr_curves.png");
            plot_pr_curves(&report, &p)?;
            written.push(p);
            let p = out.join("ap.png");
            plot_ap(&report, &p)?;
            written.push(p);
            if report
                .classes
                .iter()
                .any(|c| c.npos > 0 && !c.scores.is_empty())
            {
                let p = out.join("f1.png");
                plot_f1(&report, &p)?;
                written.push(p);
            }
        }
    }
    Ok(VocEvaluation {
        report,
        missing_results,
        written,
    })
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;

    const XML: &str = "<annotation>\n\t<folder>VOC2007</folder>\n\t<filename>000005.jpg</filename>\n\t<size><width>500</width><height>375</height><depth>3</depth></size>\n\t<object>\n\t\t<name>chair</name><pose>Rear</pose><truncated>0</truncated><difficult>0</difficult>\n\t\t<bndbox><xmin>263</xmin><ymin>211</ymin><xmax>324</xmax><ymax>339</ymax></bndbox>\n\t</object>\n\t<object>\n\t\t<name> R&amp;D box </name><truncated>1</truncated><difficult>1</difficult>\n\t\t<bndbox><xmin>1</xmin><ymin>1</ymin><xmax>1</xmax><ymax>1.5</ymax></bndbox>\n\t</object>\n</annotation>\n";

    #[test]
    fn parses_a_voc_annotation() {
        let a = parse_annotation(XML, Path::new("Annotations/000005.xml")).unwrap();
        assert_eq!(a.id, "000005");
        assert_eq!(a.filename, "000005.jpg");
        assert_eq!((a.width, a.height), (500, 375));
        assert_eq!(a.objects.len(), 2);
        let o = &a.objects[0];
        assert_eq!(o.name, "chair");
        assert_eq!(o.bndbox, [263.0, 211.0, 324.0, 339.0]);
        assert_eq!(o.bbox, [262.0, 210.0, 324.0, 339.0]);
        assert!(!o.difficult && !o.truncated);
        let o = &a.objects[1];
        assert_eq!(o.name, "R&D box");
        // The top-left pixel is [0, 0, 1, 1] in continuous corners.
        assert_eq!(o.bbox, [0.0, 0.0, 1.0, 1.5]);
        assert!(o.difficult && o.truncated);
    }

    #[test]
    fn devkit_round_trip() {
        let b = [262.0, 210.0, 324.5, 339.0];
        assert_eq!(from_devkit(to_devkit(b)), b);
    }

    fn err(xml: &str) -> String {
        parse_annotation(xml, Path::new("Annotations/x.xml"))
            .unwrap_err()
            .to_string()
    }

    #[test]
    fn bad_annotations_name_file_and_line() {
        let e = err(
            "<annotation>\n<size><width>5</width><height>5</height></size>\n<object><name>a</name>\n<bndbox><xmin>1</xmin><ymin>q</ymin><xmax>2</xmax><ymax>2</ymax></bndbox></object></annotation>",
        );
        assert!(
            e.starts_with("Annotations/x.xml:4:") && e.contains("<ymin>"),
            "{e}"
        );
        let e = err("<annotation><size><width>5</width></size></annotation>");
        assert!(e.contains("<size> has no <height>"), "{e}");
        let e = err("<annotation>\n<size><width>5</width><height>5</height>\n</annotation>");
        assert!(
            e.contains("Annotations/x.xml:") && e.contains("malformed"),
            "{e}"
        );
        let e = err("<annotation><size><width>5</width><height>5</height></size>");
        assert!(e.contains("never closed"), "{e}");
        let e = err("<foo/>");
        assert!(e.contains("not <annotation>"), "{e}");
        let e = err("");
        assert!(e.contains("no XML element"), "{e}");
        let e = err(
            "<annotation><size><width>5</width><height>5</height></size><object><name>a</name><bndbox><xmin>3</xmin><ymin>1</ymin><xmax>2</xmax><ymax>2</ymax></bndbox></object></annotation>",
        );
        assert!(e.contains("inverted"), "{e}");
        let e = err(
            "<annotation><size><width>5</width><height>5</height></size><object><name>a</name><difficult>yes</difficult><bndbox><xmin>1</xmin><ymin>1</ymin><xmax>2</xmax><ymax>2</ymax></bndbox></object></annotation>",
        );
        assert!(e.contains("<difficult> must be 0 or 1"), "{e}");
    }

    #[test]
    fn missing_files_are_named() {
        let dir = std::env::temp_dir().join(format!("vservo-voc-missing-{}", std::process::id()));
        let e = VocSplit::load(&dir, "test").unwrap_err().to_string();
        assert!(e.contains("ImageSets/Main/test.txt"), "{e}");
        std::fs::create_dir_all(dir.join("ImageSets/Main")).unwrap();
        std::fs::write(dir.join("ImageSets/Main/test.txt"), "a\nb\n").unwrap();
        std::fs::create_dir_all(dir.join("Annotations")).unwrap();
        std::fs::write(
            dir.join("Annotations/a.xml"),
            "<annotation><size><width>5</width><height>5</height></size></annotation>",
        )
        .unwrap();
        let e = VocSplit::load(&dir, "test").unwrap_err().to_string();
        assert!(e.contains("Annotations/b.xml"), "{e}");
        std::fs::write(dir.join("ImageSets/Main/test.txt"), "a\na\n").unwrap();
        let e = VocSplit::load(&dir, "test").unwrap_err().to_string();
        assert!(e.contains("test.txt:2") && e.contains("twice"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn results_files_round_trip() {
        let dir = std::env::temp_dir().join(format!("vservo-voc-results-{}", std::process::id()));
        let classes = vec!["bottle".to_string(), "chair".to_string()];
        let dets = vec![
            ImageDetection {
                image: "000001".into(),
                class: "chair".into(),
                score: 0.912_345_678_9,
                bbox: [10.25, 20.0, 30.0, 40.0],
            },
            ImageDetection {
                image: "000002".into(),
                class: "chair".into(),
                score: 0.5,
                bbox: [0.0, 0.0, 1.0, 1.0],
            },
        ];
        let paths = write_detections(&dir, "test", &classes, &dets).unwrap();
        assert_eq!(paths.len(), 2);
        assert!(paths[1].ends_with("comp4_det_test_chair.txt"));
        let text = std::fs::read_to_string(&paths[1]).unwrap();
        assert_eq!(
            text.lines().next().unwrap(),
            "000001 0.9123456789 11.25 21 30 40"
        );
        let (read, files) = read_detections(&dir, "test").unwrap();
        assert_eq!(files, classes);
        assert_eq!(read.len(), 2);
        assert_eq!(read[0].bbox, to_devkit(dets[0].bbox));
        assert_eq!(read[0].score, dets[0].score);
        std::fs::write(dir.join("comp4_det_test_box.txt"), "000001 0.5 1 2 3\n").unwrap();
        let e = read_detections(&dir, "test").unwrap_err().to_string();
        assert!(
            e.contains("comp4_det_test_box.txt:1") && e.contains("6 fields"),
            "{e}"
        );
        let bad = ImageDetection {
            class: "cat".into(),
            ..dets[0].clone()
        };
        assert!(write_detections(&dir, "test", &classes, &[bad]).is_err());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
