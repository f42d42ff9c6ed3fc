//! numpy arrays in: dtype and shape checks naming the argument, zero-copy views where the
//! memory layout allows.
//!
//! Samples are rows (numpy's convention): `x` of shape `(T, n)`. capl's learners take `n x T`
//! column-major matrices, which is the memory of a C-ordered `(T, n)` array; a Fortran-ordered
//! one is the same matrix row-major. Both are viewed without a copy; other strides are copied
//! once.

use std::borrow::Cow;

use capl::linalg::faer::{Mat, MatRef};
use numpy::ndarray::Dimension;
use numpy::{AllowTypeChange, PyArrayLikeDyn, PyUntypedArrayMethods};
use pyo3::prelude::*;

use crate::error::{PyRes, input};

/// A float64 array argument (converted from lists or other dtypes by `numpy.asarray`).
pub(crate) struct Arg<'py> {
    name: &'static str,
    arr: PyArrayLikeDyn<'py, f64, AllowTypeChange>,
}

impl<'py> Arg<'py> {
    /// Reads `obj` as a float64 array; `name` is the argument's name in messages.
    pub(crate) fn new(name: &'static str, obj: &Bound<'py, PyAny>) -> PyRes<Self> {
        let arr = obj
            .extract::<PyArrayLikeDyn<'py, f64, AllowTypeChange>>()
            .map_err(|e| {
                input(format!(
                    "{name}: expected an array of real numbers ({})",
                    e.value(obj.py())
                ))
            })?;
        Ok(Self { name, arr })
    }

    /// The shape.
    pub(crate) fn shape(&self) -> &[usize] {
        self.arr.shape()
    }

    /// The argument's name.
    pub(crate) fn name(&self) -> &'static str {
        self.name
    }

    /// Fails unless the array has `ndim` dimensions.
    pub(crate) fn expect_ndim(&self, ndims: &[usize], what: &str) -> PyRes<()> {
        if ndims.contains(&self.shape().len()) {
            Ok(())
        } else {
            Err(input(format!(
                "{}: expected {what}, got an array of shape {:?}",
                self.name,
                self.shape()
            )))
        }
    }

    /// The entries in C order: borrowed when the array is C-contiguous, else copied.
    pub(crate) fn c_order(&self) -> Cow<'_, [f64]> {
        if self.arr.is_c_contiguous()
            && let Ok(s) = self.arr.as_slice()
        {
            return Cow::Borrowed(s);
        }
        Cow::Owned(self.arr.as_array().iter().copied().collect())
    }

    /// Fails naming the first NaN or infinite entry.
    pub(crate) fn check_finite(&self) -> PyRes<()> {
        let a = self.arr.as_array();
        if let Some((idx, v)) = a.indexed_iter().find(|(_, v)| !v.is_finite()) {
            return Err(input(format!(
                "{}{:?} is {v}: capl needs finite values (drop or interpolate the sample)",
                self.name,
                idx.slice().to_vec()
            )));
        }
        Ok(())
    }

    /// A `(T, n)` array as an `n x T` matrix (sample `t` is column `t`), without a copy for
    /// C or Fortran order. `n` must equal `cols` when given.
    pub(crate) fn samples(&self, cols: Option<usize>) -> PyRes<Samples<'_>> {
        self.expect_ndim(&[2], "a (T, n) array: one sample per row")?;
        let (t, n) = (self.shape()[0], self.shape()[1]);
        if let Some(c) = cols
            && c != n
        {
            return Err(input(format!(
                "{}: expected {c} columns (one per joint or state entry), got shape {:?}",
                self.name,
                self.shape()
            )));
        }
        self.check_finite()?;
        let storage = match self.arr.as_slice() {
            Ok(s) if self.arr.is_c_contiguous() => Storage::C(s),
            Ok(s) if self.arr.is_fortran_contiguous() => Storage::F(s),
            _ => {
                let view = self.arr.as_array();
                Storage::Owned(Mat::from_fn(n, t, |i, k| view[[k, i]]))
            }
        };
        Ok(Samples { storage, n, t })
    }
}

enum Storage<'a> {
    C(&'a [f64]),
    F(&'a [f64]),
    Owned(Mat<f64>),
}

/// A view of a `(T, n)` array as an `n x T` matrix.
pub(crate) struct Samples<'a> {
    storage: Storage<'a>,
    n: usize,
    t: usize,
}

impl Samples<'_> {
    /// The `n x T` view.
    pub(crate) fn mat(&self) -> MatRef<'_, f64> {
        match &self.storage {
            Storage::C(s) => MatRef::from_column_major_slice(s, self.n, self.t),
            Storage::F(s) => MatRef::from_row_major_slice(s, self.n, self.t),
            Storage::Owned(m) => m.as_ref(),
        }
    }

    /// Samples `T`.
    pub(crate) fn len(&self) -> usize {
        self.t
    }

    /// Columns `n`.
    pub(crate) fn dim(&self) -> usize {
        self.n
    }
}

/// One argument or a list of them (one per demonstration).
pub(crate) fn one_or_many<'py>(
    name: &'static str,
    obj: &Bound<'py, PyAny>,
) -> PyRes<Vec<Arg<'py>>> {
    let args = if let Ok(list) = obj.cast::<pyo3::types::PyList>() {
        list.iter()
            .map(|o| Arg::new(name, &o))
            .collect::<PyRes<Vec<_>>>()?
    } else if let Ok(tuple) = obj.cast::<pyo3::types::PyTuple>() {
        tuple
            .iter()
            .map(|o| Arg::new(name, &o))
            .collect::<PyRes<Vec<_>>>()?
    } else {
        vec![Arg::new(name, obj)?]
    };
    if args.is_empty() {
        return Err(input(format!(
            "{name}: an empty list; give at least one demonstration"
        )));
    }
    Ok(args)
}

/// An `n x T` matrix as a C-ordered `(T, n)` array's entries.
pub(crate) fn rows_of(m: MatRef<'_, f64>) -> Vec<f64> {
    let (n, t) = (m.nrows(), m.ncols());
    let mut out = Vec::with_capacity(n * t);
    for k in 0..t {
        for i in 0..n {
            out.push(m[(i, k)]);
        }
    }
    out
}
