//! `p3._core`: thin pyo3 bindings of `p3-core`. Each module here mirrors one core module and only
//! converts arrays and maps errors; the logic lives in the core. The GIL is released around real work.

mod arrays;
mod errors;
mod metrics;
mod oracle;
mod projection;
mod se2;
mod shapes;
mod sim;
mod workspace;

use pyo3::prelude::*;

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    errors::register(m)?;

    m.add_class::<se2::PySE2>()?;
    m.add_function(wrap_pyfunction!(se2::se2_compose, m)?)?;
    m.add_function(wrap_pyfunction!(se2::se2_inverse, m)?)?;
    m.add_function(wrap_pyfunction!(se2::se2_relative, m)?)?;
    m.add_function(wrap_pyfunction!(se2::se2_interpolate, m)?)?;
    m.add_function(wrap_pyfunction!(se2::se2_transform_points, m)?)?;
    m.add_function(wrap_pyfunction!(se2::wrap_angles, m)?)?;
    m.add_function(wrap_pyfunction!(se2::angle_distance, m)?)?;

    m.add_class::<workspace::PyWorkspace>()?;

    m.add_class::<projection::PyCamera>()?;
    m.add_function(wrap_pyfunction!(projection::ravens_default_cameras, m)?)?;
    m.add_function(wrap_pyfunction!(projection::depth_to_points, m)?)?;
    m.add_function(wrap_pyfunction!(projection::heightmap, m)?)?;
    m.add_function(wrap_pyfunction!(projection::fuse, m)?)?;

    m.add_class::<shapes::PyShape>()?;
    m.add_class::<shapes::PyGripper>()?;
    m.add_function(wrap_pyfunction!(shapes::shape_names, m)?)?;
    m.add_function(wrap_pyfunction!(shapes::shape_info, m)?)?;
    m.add_function(wrap_pyfunction!(shapes::task_shapes, m)?)?;

    m.add_class::<oracle::PyScene>()?;
    m.add_class::<oracle::PyGraspSegment>()?;
    m.add_class::<oracle::PyOracle>()?;

    m.add_function(wrap_pyfunction!(metrics::attention_error, m)?)?;
    m.add_function(wrap_pyfunction!(metrics::transport_error, m)?)?;
    m.add_function(wrap_pyfunction!(metrics::execution_error, m)?)?;

    m.add_class::<sim::PyEnv>()?;
    m.add_class::<sim::PyObservation>()?;
    m.add_class::<sim::PyStepResult>()?;
    m.add_class::<sim::PyGraspResult>()?;
    m.add_function(wrap_pyfunction!(sim::task_names, m)?)?;
    m.add_function(wrap_pyfunction!(sim::simulate_grasp, m)?)?;
    m.add_function(wrap_pyfunction!(sim::sim_params, m)?)?;
    m.add_function(wrap_pyfunction!(sim::friction_radius, m)?)?;
    Ok(())
}
