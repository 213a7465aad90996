//! numpy arrays in and out: made in one call from native bytes, read straight from a
//! float64 buffer where one is given, and the whole numbers and rows of points the functions
//! take, refused naming the argument.

#[allow(unused_imports)]
use super::*;

/// numpy's `ndarray` type, looked up once: numpy is imported at run time, not linked.
pub(super) static NDARRAY: PyOnceLock<Py<PyAny>> = PyOnceLock::new();

/// A numpy array of `shape` over `bytes` (native byte order, `dtype`), in one call.
pub(super) fn array<'py>(
    py: Python<'py>,
    bytes: Vec<u8>,
    dtype: &str,
    shape: &[usize],
) -> PyResult<Bound<'py, PyAny>> {
    let ndarray = NDARRAY.get_or_try_init(py, || -> PyResult<Py<PyAny>> {
        Ok(py.import("numpy")?.getattr("ndarray")?.unbind())
    })?;
    let kwargs = PyDict::new(py);
    kwargs.set_item("buffer", PyByteArray::new(py, &bytes))?;
    ndarray
        .bind(py)
        .call((PyTuple::new(py, shape)?, dtype), Some(&kwargs))
}

/// A float64 array of `values` with `shape`.
pub(super) fn f64s<'py>(
    py: Python<'py>,
    values: &[f64],
    shape: &[usize],
) -> PyResult<Bound<'py, PyAny>> {
    array(
        py,
        values.iter().flat_map(|v| v.to_ne_bytes()).collect(),
        "float64",
        shape,
    )
}

/// A uint64 array of `values`.
pub(super) fn u64s<'py>(py: Python<'py>, values: &[u64]) -> PyResult<Bound<'py, PyAny>> {
    array(
        py,
        values.iter().flat_map(|v| v.to_ne_bytes()).collect(),
        "uint64",
        &[values.len()],
    )
}

/// A bool array of `values`.
pub(super) fn bools<'py>(py: Python<'py>, values: &[bool]) -> PyResult<Bound<'py, PyAny>> {
    array(
        py,
        values.iter().map(|&v| u8::from(v)).collect(),
        "bool",
        &[values.len()],
    )
}

/// `obj` as float64 values and their shape: read straight from a C-contiguous float64 buffer
/// (a numpy array, a row of one), else converted by numpy (lists, integer dtypes). None, and
/// arrays of anything but real numbers (complex, objects, text), are refused: numpy would turn
/// None into NaN and drop an imaginary part.
pub(super) fn f64_values(
    py: Python<'_>,
    obj: &Bound<'_, PyAny>,
    field: &str,
) -> PyResult<(Vec<f64>, Vec<usize>)> {
    if let Ok(buf) = PyBuffer::<f64>::get(obj)
        && buf.is_c_contiguous()
    {
        return Ok((buf.to_vec(py)?, buf.shape().to_vec()));
    }
    if obj.is_none() {
        return Err(field_error(field, "None, not an array of numbers"));
    }
    let np = py.import("numpy")?;
    let a = np
        .call_method1("asarray", (obj,))
        .map_err(|e| field_error(field, format!("not an array of numbers ({e})")))?;
    let dtype = a.getattr("dtype")?;
    let kind: String = dtype.getattr("kind")?.extract()?;
    if !["b", "i", "u", "f"].contains(&kind.as_str()) {
        let why = if kind == "c" {
            "complex numbers (the imaginary part would be lost): give real numbers"
        } else {
            "not an array of real numbers"
        };
        return Err(field_error(field, format!("dtype {dtype}: {why}")));
    }
    // The shape before conversion: ascontiguousarray makes a scalar one of shape (1,).
    let shape: Vec<usize> = a.getattr("shape")?.extract()?;
    let a = np
        .call_method1("ascontiguousarray", (a, "float64"))
        .map_err(|e| field_error(field, format!("not an array of numbers ({e})")))?;
    let buf =
        PyBuffer::<f64>::get(&a).map_err(|_| field_error(field, "not an array of numbers"))?;
    Ok((buf.to_vec(py)?, shape))
}

/// A whole-number argument (≥ 0) whose conversion error waits until [`Whole::get`] names the
/// argument: a negative or huge int would otherwise raise OverflowError, not BodySchemaError.
/// Its defaults are not literals, so the functions taking one spell out their text signature.
pub(super) struct Whole(pub(super) Result<u64, String>);

impl<'a, 'py> FromPyObject<'a, 'py> for Whole {
    type Error = PyErr;

    fn extract(obj: Borrowed<'a, 'py, PyAny>) -> PyResult<Self> {
        if let Ok(v) = obj.extract::<u64>() {
            return Ok(Whole(Ok(v)));
        }
        // At most 40 characters of the value (a huge int's digits are not echoed).
        let mut shown = obj
            .repr()
            .map(|r| r.to_string())
            .unwrap_or_else(|_| format!("a {}", obj.get_type()));
        if shown.chars().count() > 40 {
            shown = shown.chars().take(37).collect::<String>() + "...";
        }
        let why = match obj.extract::<i64>() {
            Ok(v) if v < 0 => "is negative: give a whole number >= 0",
            _ if obj.is_instance_of::<pyo3::types::PyInt>() => "is over 2**64 - 1",
            _ => "is not a whole number",
        };
        Ok(Whole(Err(format!("{shown} {why}"))))
    }
}

impl Whole {
    /// The number, or a [`BodySchemaError`] naming `field`.
    pub(super) fn get(self, field: &str) -> PyResult<u64> {
        self.0.map_err(|m| field_error(field, m))
    }

    /// [`Whole::get`] as a count.
    pub(super) fn count(self, field: &str) -> PyResult<usize> {
        let v = self.get(field)?;
        usize::try_from(v).map_err(|_| field_error(field, format!("{v} is too large")))
    }
}

/// Rows of `width` values from a 1-D (one row) or 2-D array; the bool says it was 1-D.
pub(super) fn rows(
    py: Python<'_>,
    obj: &Bound<'_, PyAny>,
    width: usize,
    field: &str,
) -> PyResult<(Vec<f64>, usize, bool)> {
    let (v, shape) = f64_values(py, obj, field)?;
    let (n, single) = match shape.as_slice() {
        [w] if *w == width => (1, true),
        [n, w] if *w == width => (*n, false),
        _ => {
            return Err(field_error(
                field,
                format!("shape {shape:?}: expected ({width},) or (N, {width})"),
            ));
        }
    };
    if let Some(i) = v.iter().position(|x| !x.is_finite()) {
        return Err(field_error(
            field,
            format!("value {} (row {}) is not finite", v[i], i / width.max(1)),
        ));
    }
    Ok((v, n, single))
}

/// Points of a flat `[x, y, z, ...]` buffer.
pub(super) fn points3(v: &[f64]) -> Vec<[f64; 3]> {
    v.chunks_exact(3).map(|p| [p[0], p[1], p[2]]).collect()
}
