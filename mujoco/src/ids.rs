//! Typed ids, so that a geom id cannot be passed where a body id is expected.

macro_rules! typed_id {
    ($(#[$doc:meta] $name:ident = $kind:literal, $obj:ident;)*) => {
        $(
            #[$doc]
            #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
            pub struct $name(pub(crate) usize);

            impl $name {
                /// The object kind, as used in error messages.
                pub const KIND: &'static str = $kind;
                pub(crate) const OBJ: mujoco_sys::mjtObj = mujoco_sys::$obj;

                /// The index into MuJoCo's arrays for this kind of object.
                pub fn index(self) -> usize {
                    self.0
                }
            }
        )*
    };
}

typed_id! {
    /// A body of a model.
    BodyId = "body", mjtObj__mjOBJ_BODY;
    /// A joint of a model.
    JointId = "joint", mjtObj__mjOBJ_JOINT;
    /// A geom of a model.
    GeomId = "geom", mjtObj__mjOBJ_GEOM;
    /// A site of a model.
    SiteId = "site", mjtObj__mjOBJ_SITE;
    /// A camera of a model.
    CameraId = "camera", mjtObj__mjOBJ_CAMERA;
    /// An actuator of a model.
    ActuatorId = "actuator", mjtObj__mjOBJ_ACTUATOR;
    /// A sensor of a model.
    SensorId = "sensor", mjtObj__mjOBJ_SENSOR;
}
