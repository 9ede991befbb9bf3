"""Controllers: standing PD and the walking centroidal MPC, which builds and solves a QP per MPC step
(layer: controller)."""
