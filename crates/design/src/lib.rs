//! Control-design toolbox: Riccati equations, LQR, pole placement, discretisation, Kalman gains
