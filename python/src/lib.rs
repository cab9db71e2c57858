//! `smformer._smformer`: the smf-stereo [`Predictor`] as a Python class (pyo3). The pure-Python
//! layer (`python/smformer/__init__.py`) turns torch tensors and other dtypes into the contiguous
//! `H × W × 3` numpy arrays taken here. Every error of ours becomes a Python exception carrying the
//! same message as `smf infer` prints; the network runs with the GIL released.

use numpy::{PyArray1, PyArrayDyn, PyArrayMethods, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::exceptions::{PyOSError, PyRuntimeError, PyTypeError, PyValueError};
use pyo3::prelude::*;
use smf_stereo::predictor::to_vec;
use smf_stereo::{rgb_tensor, Error, Predictor, RgbElement, Tensor};
use std::sync::Mutex;

/// The Python exception for one of our errors: bad input or checkpoint → `ValueError`, a file that
/// cannot be read → `OSError`, libtorch failing (e.g. out of memory) → `RuntimeError`.
fn py_err(e: Error) -> PyErr {
    let msg = e.to_string();
    match e {
        Error::Io { .. } => PyOSError::new_err(msg),
        Error::Torch(_) => PyRuntimeError::new_err(msg),
        _ => PyValueError::new_err(msg),
    }
}

/// `(height, width)` of an `H × W × 3` image array, or a `ValueError` naming `what`.
fn image_size(what: &str, shape: &[usize]) -> PyResult<(usize, usize)> {
    match shape {
        [h, w, 3] if *h > 0 && *w > 0 => Ok((*h, *w)),
        _ => Err(PyValueError::new_err(format!("{what}: expected an H x W x 3 RGB array, got shape {shape:?}"))),
    }
}

/// The pair as the network's `[3, H, W]` input tensors (copied once, with the GIL held).
fn pair_tensors<T: RgbElement + numpy::Element>(left: &Bound<'_, PyArrayDyn<T>>, right: &Bound<'_, PyArrayDyn<T>>) -> PyResult<(Tensor, Tensor, usize, usize)> {
    let (l, r): (PyReadonlyArrayDyn<T>, PyReadonlyArrayDyn<T>) = (left.try_readonly()?, right.try_readonly()?);
    let (h, w) = image_size("left image", l.shape())?;
    if r.shape() != l.shape() {
        return Err(PyValueError::new_err(format!("right image: shape {:?}, the left image has {:?}", r.shape(), l.shape())));
    }
    let slice = |what: &str, a: &PyReadonlyArrayDyn<T>| -> PyResult<Tensor> {
        let s = a.as_slice().map_err(|_| PyValueError::new_err(format!("{what}: the array is not C-contiguous")))?;
        rgb_tensor(what, s, w, h).map_err(py_err)
    };
    Ok((slice("left image", &l)?, slice("right image", &r)?, h, w))
}

/// A stereo network with its weights (`smformer.Predictor` wraps it).
#[pyclass(name = "Predictor", module = "smformer._smformer", frozen)]
struct PyPredictor {
    inner: Mutex<Predictor>,
    checkpoint: String,
    device: String,
}

#[pymethods]
impl PyPredictor {
    /// The network a training checkpoint was made with, with its weights, on `device`
    /// ("cpu", "cuda", "cuda:N" or "auto").
    #[staticmethod]
    #[pyo3(signature = (path, device = "auto"))]
    fn from_checkpoint(py: Python<'_>, path: std::path::PathBuf, device: &str) -> PyResult<Self> {
        let dev = smf_stereo::device(device).map_err(py_err)?;
        let p = py.allow_threads(|| Predictor::from_checkpoint(&path, dev)).map_err(py_err)?;
        let device = match dev {
            smf_stereo::Device::Cpu => "cpu".to_string(),
            smf_stereo::Device::Cuda(i) => format!("cuda:{i}"),
            other => format!("{other:?}").to_lowercase(),
        };
        Ok(Self { inner: Mutex::new(p), checkpoint: path.display().to_string(), device })
    }

    /// Left-view disparity (float32 `H × W`, px) of two `H × W × 3` RGB arrays, uint8 (0..255) or
    /// float32 (0..1); with `confidence`, also its confidence in (0, 1] (`left_right` adds the
    /// left-right check: one more pass).
    #[pyo3(signature = (left, right, confidence = false, left_right = false))]
    fn predict<'py>(&self, py: Python<'py>, left: &Bound<'py, PyAny>, right: &Bound<'py, PyAny>, confidence: bool, left_right: bool) -> PyResult<PyObject> {
        let (l, r, h, w) = if let (Ok(l), Ok(r)) = (left.downcast::<PyArrayDyn<u8>>(), right.downcast::<PyArrayDyn<u8>>()) {
            pair_tensors(l, r)?
        } else if let (Ok(l), Ok(r)) = (left.downcast::<PyArrayDyn<f32>>(), right.downcast::<PyArrayDyn<f32>>()) {
            pair_tensors(l, r)?
        } else {
            let kind = |x: &Bound<'py, PyAny>| x.getattr("dtype").map(|d| d.to_string()).unwrap_or_else(|_| x.get_type().to_string());
            return Err(PyTypeError::new_err(format!("left and right images: expected two numpy arrays of one dtype, uint8 or float32, got {} and {}", kind(left), kind(right))));
        };
        let (disp, conf) = py.allow_threads(move || self.run(&l, &r, confidence, left_right)).map_err(py_err)?;
        let array = |v: Vec<f32>| -> PyResult<PyObject> { Ok(PyArray1::from_vec(py, v).reshape([h, w])?.into_any().unbind()) };
        match conf {
            None => array(disp),
            Some(c) => Ok((array(disp)?, array(c)?).into_pyobject(py)?.into_any().unbind()),
        }
    }

    /// The largest disparity the network searches (px).
    #[getter]
    fn max_disp(&self) -> PyResult<i64> {
        Ok(self.lock()?.config().cost.maxdisp)
    }

    /// The network's name (its preset).
    #[getter]
    fn network(&self) -> PyResult<String> {
        Ok(self.lock()?.config().name.clone())
    }

    /// The device the network runs on (`cpu`, `cuda:N`).
    #[getter]
    fn device(&self) -> String {
        self.device.clone()
    }

    fn __repr__(&self) -> PyResult<String> {
        Ok(format!("Predictor(checkpoint={:?}, network={:?}, device={:?})", self.checkpoint, self.network()?, self.device))
    }
}

impl PyPredictor {
    fn lock(&self) -> PyResult<std::sync::MutexGuard<'_, Predictor>> {
        self.inner.lock().map_err(|_| PyRuntimeError::new_err("the predictor failed in another thread"))
    }

    /// The disparity (and confidence) as row-major vectors; runs without the GIL.
    fn run(&self, l: &Tensor, r: &Tensor, confidence: bool, left_right: bool) -> Result<(Vec<f32>, Option<Vec<f32>>), Error> {
        let p = self.inner.lock().map_err(|_| Error::invalid("predictor", "failed in another thread"))?;
        if confidence {
            let (d, c) = p.predict_with_confidence(l, r, left_right)?;
            Ok((to_vec(&d)?, Some(to_vec(&c)?)))
        } else {
            Ok((to_vec(&p.predict(l, r)?)?, None))
        }
    }
}

/// The native half of the `smformer` package.
#[pymodule]
fn _smformer(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyPredictor>()?;
    m.add("TORCH_VERSION", env!("SMF_TORCH_VERSION"))?;
    Ok(())
}
