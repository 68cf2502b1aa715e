//! Conversions between Python objects and the driver's configuration values and JSON reports,
//! and the column tables (dict of 1-D numpy arrays) the stage artifacts travel in.

use numpy::{PyArray1, PyArrayMethods, PyUntypedArrayMethods};
use pyo3::exceptions::{PyKeyError, PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict, PyFloat, PyInt, PyList, PyString, PyTuple};
use serde_json::Value;
use snowpen::config::Config;

/// A Python value as a TOML value (`bool`, `int`, `float`, `str`, lists/tuples, dicts;
/// numpy scalars through `float()`/`int()`). `None` gives `None`: the key keeps its default.
pub fn py_to_toml(key: &str, v: &Bound<'_, PyAny>) -> PyResult<Option<toml::Value>> {
    if v.is_none() {
        return Ok(None);
    }
    if v.is_instance_of::<PyBool>() {
        return Ok(Some(toml::Value::Boolean(v.extract()?)));
    }
    if v.is_instance_of::<PyInt>() {
        return Ok(Some(toml::Value::Integer(v.extract().map_err(|_| {
            PyValueError::new_err(format!("parameter `{key}`: integer out of range"))
        })?)));
    }
    if v.is_instance_of::<PyFloat>() {
        return Ok(Some(toml::Value::Float(v.extract()?)));
    }
    if v.is_instance_of::<PyString>() {
        return Ok(Some(toml::Value::String(v.extract()?)));
    }
    if let Ok(d) = v.cast::<PyDict>() {
        let mut t = toml::Table::new();
        for (k, x) in d.iter() {
            let k: String = k.extract().map_err(|_| {
                PyTypeError::new_err(format!("parameter `{key}`: dictionary keys must be str"))
            })?;
            if let Some(x) = py_to_toml(&format!("{key}.{k}"), &x)? {
                t.insert(k, x);
            }
        }
        return Ok(Some(toml::Value::Table(t)));
    }
    if v.is_instance_of::<PyList>() || v.is_instance_of::<PyTuple>() {
        let mut out = Vec::new();
        for (i, x) in v.try_iter()?.enumerate() {
            match py_to_toml(&format!("{key}[{i}]"), &x?)? {
                Some(x) => out.push(x),
                None => {
                    return Err(PyTypeError::new_err(format!(
                        "parameter `{key}`: None inside a list"
                    )))
                }
            }
        }
        return Ok(Some(toml::Value::Array(out)));
    }
    // numpy scalars and other numbers.
    let np_integer = v
        .py()
        .import("numpy")
        .and_then(|np| np.getattr("integer"))
        .and_then(|t| v.is_instance(&t))
        .unwrap_or(false);
    if np_integer {
        return Ok(Some(toml::Value::Integer(
            v.call_method0("__int__")?.extract()?,
        )));
    }
    if let Ok(f) = v.call_method0("__float__").and_then(|f| f.extract::<f64>()) {
        return Ok(Some(toml::Value::Float(f)));
    }
    Err(PyTypeError::new_err(format!(
        "parameter `{key}`: cannot use a {} as a parameter value (bool, int, float, str, list or dict)",
        v.get_type().name()?
    )))
}

/// A configuration with `section.key = value` for every keyword argument.
pub fn section_config(section: &str, kwargs: Option<&Bound<'_, PyDict>>) -> PyResult<Config> {
    let mut config = Config::new();
    add_section(&mut config, section, kwargs)?;
    Ok(config)
}

/// Adds `section.key = value` for every keyword argument to `config`.
pub fn add_section(
    config: &mut Config,
    section: &str,
    kwargs: Option<&Bound<'_, PyDict>>,
) -> PyResult<()> {
    let Some(kwargs) = kwargs else {
        return Ok(());
    };
    for (k, v) in kwargs.iter() {
        let k: String = k.extract()?;
        if let Some(v) = py_to_toml(&k, &v)? {
            config
                .set_value(&format!("{section}.{k}"), v)
                .map_err(|e| crate::errors::parameter_error(&e))?;
        }
    }
    Ok(())
}

/// A JSON value as a Python object (objects → dict, arrays → list, null → None).
pub fn json_to_py<'py>(py: Python<'py>, v: &Value) -> PyResult<Bound<'py, PyAny>> {
    Ok(match v {
        Value::Null => py.None().into_bound(py),
        Value::Bool(b) => PyBool::new(py, *b).to_owned().into_any(),
        Value::Number(n) => {
            if let Some(i) = n.as_i64() {
                i.into_pyobject(py)?.into_any()
            } else if let Some(u) = n.as_u64() {
                u.into_pyobject(py)?.into_any()
            } else {
                n.as_f64().unwrap_or(f64::NAN).into_pyobject(py)?.into_any()
            }
        }
        Value::String(s) => PyString::new(py, s).into_any(),
        Value::Array(a) => {
            let l = PyList::empty(py);
            for x in a {
                l.append(json_to_py(py, x)?)?;
            }
            l.into_any()
        }
        Value::Object(m) => {
            let d = PyDict::new(py);
            for (k, x) in m {
                d.set_item(k, json_to_py(py, x)?)?;
            }
            d.into_any()
        }
    })
}

/// Serialises `v` and converts it to a Python object.
pub fn to_py<'py, T: serde::Serialize + ?Sized>(
    py: Python<'py>,
    v: &T,
) -> PyResult<Bound<'py, PyAny>> {
    let v = serde_json::to_value(v).map_err(|e| crate::errors::snowpen_error(&e.into()))?;
    json_to_py(py, &v)
}

/// Builds a column table: a dict of 1-D numpy arrays, in column order.
pub struct Table<'py> {
    dict: Bound<'py, PyDict>,
}

impl<'py> Table<'py> {
    /// An empty table.
    pub fn new(py: Python<'py>) -> Self {
        Self {
            dict: PyDict::new(py),
        }
    }

    /// Adds a column (moved into numpy without a copy).
    pub fn col<T: numpy::Element>(self, name: &str, values: Vec<T>) -> PyResult<Self> {
        let py = self.dict.py();
        self.dict.set_item(name, PyArray1::from_vec(py, values))?;
        Ok(self)
    }

    /// Adds an f64 column whose missing values are NaN.
    pub fn opt(self, name: &str, values: impl Iterator<Item = Option<f64>>) -> PyResult<Self> {
        self.col(name, values.map(|v| v.unwrap_or(f64::NAN)).collect())
    }

    /// The dict.
    pub fn done(self) -> Bound<'py, PyDict> {
        self.dict
    }
}

/// Reads the columns of a table given as any mapping of column name → 1-D array-like
/// (a dict of numpy arrays, a `pandas.DataFrame`, a structured numpy array).
pub struct ColumnReader<'py> {
    table: Bound<'py, PyAny>,
    what: &'static str,
    rows: Option<usize>,
}

impl<'py> ColumnReader<'py> {
    /// Wraps `table`; `what` names it in errors (e.g. "grain table").
    pub fn new(table: &Bound<'py, PyAny>, what: &'static str) -> Self {
        Self {
            table: table.clone(),
            what,
            rows: None,
        }
    }

    fn column<T: numpy::Element + Copy>(&mut self, name: &str, dtype: &str) -> PyResult<Vec<T>> {
        let py = self.table.py();
        let col = self
            .table
            .get_item(name)
            .map_err(|_| PyKeyError::new_err(format!("{}: missing column `{name}`", self.what)))?;
        let np = py.import("numpy")?;
        let arr = np.call_method1("asarray", (col, dtype)).map_err(|e| {
            PyTypeError::new_err(format!(
                "{}: column `{name}` cannot be read as {dtype}: {e}",
                self.what
            ))
        })?;
        let arr = arr.cast_into::<PyArray1<T>>().map_err(|_| {
            PyTypeError::new_err(format!(
                "{}: column `{name}` must be one-dimensional",
                self.what
            ))
        })?;
        let n = arr.len();
        match self.rows {
            Some(r) if r != n => {
                return Err(PyValueError::new_err(format!(
                    "{}: column `{name}` has {n} rows, the columns before it {r}",
                    self.what
                )))
            }
            _ => self.rows = Some(n),
        }
        Ok(arr.readonly().as_array().iter().copied().collect())
    }

    /// An f64 column.
    pub fn f64(&mut self, name: &str) -> PyResult<Vec<f64>> {
        self.column(name, "float64")
    }

    /// A u32 column (values must fit: checked through int64).
    pub fn u32(&mut self, name: &str) -> PyResult<Vec<u32>> {
        let v: Vec<i64> = self.column(name, "int64")?;
        v.into_iter()
            .enumerate()
            .map(|(i, x)| {
                u32::try_from(x).map_err(|_| {
                    PyValueError::new_err(format!(
                        "{}: column `{name}` row {i}: {x} is not an id in 0..=4294967295",
                        self.what
                    ))
                })
            })
            .collect()
    }

    /// A u64 column.
    pub fn u64(&mut self, name: &str) -> PyResult<Vec<u64>> {
        let v: Vec<i64> = self.column(name, "int64")?;
        v.into_iter()
            .enumerate()
            .map(|(i, x)| {
                u64::try_from(x).map_err(|_| {
                    PyValueError::new_err(format!(
                        "{}: column `{name}` row {i}: {x} must be ≥ 0",
                        self.what
                    ))
                })
            })
            .collect()
    }

    /// A bool column.
    pub fn bool(&mut self, name: &str) -> PyResult<Vec<bool>> {
        self.column(name, "bool")
    }

    /// Three f64 columns `<prefix>x<suffix>`, … as `[x, y, z]` rows.
    pub fn xyz(&mut self, names: [&str; 3]) -> PyResult<Vec<[f64; 3]>> {
        let (x, y, z) = (
            self.f64(names[0])?,
            self.f64(names[1])?,
            self.f64(names[2])?,
        );
        Ok(x.into_iter()
            .zip(y)
            .zip(z)
            .map(|((x, y), z)| [x, y, z])
            .collect())
    }

    /// Number of rows (after at least one column was read).
    pub fn rows(&self) -> usize {
        self.rows.unwrap_or(0)
    }
}
