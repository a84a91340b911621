!----------------------------------------------------------------------
! valrod benchmark: AUTO-07p model of the variable-arc-length elastica
! (scaled equations and boundary conditions of shared/DESIGN.md).
!
! State U(1:13) = F1 F2 F3 M1 M2 M3 q0 q1 q2 q3 x y z  (F, M body frame),
! s in [0,1], y' = st * f(y).
!
! Parameters
!   PAR(1) = phi    twist angle of the sleeve end (principal parameter)
!   PAR(2) = st     total arc length / span (fixed)
!   PAR(3) = eps    unfolding parameter of the rotational symmetry (~0)
!   PAR(4) = Q      torque M1(0)      (solution measure, set in PVLS)
!   PAR(5) = T      axial force F1(1) (solution measure, set in PVLS)
!   PAR(6) = alpha  EI/GJ (fixed, 1)
!   PAR(7) = Qc     torque as a true parameter, used only when NBC = 14
!                   (extra condition M1(0) = PAR(7); continuation in Q
!                   locates the torque maximum Q_cr as a fold)
!   PAR(11) is left alone (AUTO stores the data-file period there).
!
! Symmetry: rotating the pairs (F2,F3), (M2,M3), (q2,q3), (y,z) by one
! angle maps solutions to solutions.  It is removed by
!   * the integral phase condition  int G(U_old).U ds = 0,
!     G(a,b) = (-b,a) on each pair (ICND, NINT = 1), and
!   * the unfolding term eps * R^T (e_x x r) added to F'.  With it the
!     x-torque N = e_x.(R M + r x R F) obeys N' = eps*|R^T(e_x x r)|^2
!     while M1' = 0, and the boundary conditions force N(1)-N(0) =
!     M1(1)-M1(0) = 0, so eps = 0 on every non-straight solution; its
!     computed value measures the discretisation error.
! Count: NBC + NINT - NDIM + 1 = 13 + 1 - 13 + 1 = 2 free parameters
! (phi, eps); ICP = [1, 3, 4, 5] prints Q and T as overspecified ones.
!----------------------------------------------------------------------

SUBROUTINE FUNC(NDIM,U,ICP,PAR,IJAC,F,DFDU,DFDP)
  IMPLICIT NONE
  INTEGER, INTENT(IN) :: NDIM, ICP(*), IJAC
  DOUBLE PRECISION, INTENT(IN) :: U(NDIM), PAR(*)
  DOUBLE PRECISION, INTENT(OUT) :: F(NDIM)
  DOUBLE PRECISION, INTENT(INOUT) :: DFDU(NDIM,NDIM), DFDP(NDIM,*)

  DOUBLE PRECISION :: ST, EPS, ALPHA, W1, W2, W3
  DOUBLE PRECISION :: F1, F2, F3, M1, M2, M3, Q0, Q1, Q2, Q3, Y, Z
  DOUBLE PRECISION :: R11, R12, R13, R21, R22, R23, R31, R32, R33

  ST = PAR(2)
  EPS = PAR(3)
  ALPHA = PAR(6)

  F1 = U(1); F2 = U(2); F3 = U(3)
  M1 = U(4); M2 = U(5); M3 = U(6)
  Q0 = U(7); Q1 = U(8); Q2 = U(9); Q3 = U(10)
  Y = U(12); Z = U(13)

  W1 = ALPHA*M1
  W2 = M2
  W3 = M3

  ! rotation matrix (body -> space) from the quaternion
  R11 = Q0*Q0 + Q1*Q1 - Q2*Q2 - Q3*Q3
  R12 = 2.0D0*(Q1*Q2 - Q0*Q3)
  R13 = 2.0D0*(Q1*Q3 + Q0*Q2)
  R21 = 2.0D0*(Q1*Q2 + Q0*Q3)
  R22 = Q0*Q0 - Q1*Q1 + Q2*Q2 - Q3*Q3
  R23 = 2.0D0*(Q2*Q3 - Q0*Q1)
  R31 = 2.0D0*(Q1*Q3 - Q0*Q2)
  R32 = 2.0D0*(Q2*Q3 + Q0*Q1)
  R33 = Q0*Q0 - Q1*Q1 - Q2*Q2 + Q3*Q3

  ! F' = st (F x w) + eps R^T (0, -z, y)
  F(1) = ST*(F2*W3 - F3*W2) + EPS*(-R21*Z + R31*Y)
  F(2) = ST*(F3*W1 - F1*W3) + EPS*(-R22*Z + R32*Y)
  F(3) = ST*(F1*W2 - F2*W1) + EPS*(-R23*Z + R33*Y)
  ! M' = st (M x w + F x e1)
  F(4) = ST*(M2*W3 - M3*W2)
  F(5) = ST*(M3*W1 - M1*W3 + F3)
  F(6) = ST*(M1*W2 - M2*W1 - F2)
  ! q' = (st/2) q (x) (0, w)
  F(7)  = 0.5D0*ST*(-Q1*W1 - Q2*W2 - Q3*W3)
  F(8)  = 0.5D0*ST*( Q0*W1 + Q2*W3 - Q3*W2)
  F(9)  = 0.5D0*ST*( Q0*W2 + Q3*W1 - Q1*W3)
  F(10) = 0.5D0*ST*( Q0*W3 + Q1*W2 - Q2*W1)
  ! r' = st R e1
  F(11) = ST*R11
  F(12) = ST*R21
  F(13) = ST*R31
END SUBROUTINE FUNC

SUBROUTINE STPNT(NDIM,U,PAR,T)
  ! Parameters only: the starting solution comes from the data file
  ! (AUTO constant dat='valrod', columns s, U(1..13)), written by
  ! run_auto.py from the planar elastica at phi = 0.  PAR(2) (st) is
  ! overridden from the constants (PAR={2: st}).
  IMPLICIT NONE
  INTEGER, INTENT(IN) :: NDIM
  DOUBLE PRECISION, INTENT(INOUT) :: U(NDIM), PAR(*)
  DOUBLE PRECISION, INTENT(IN) :: T
  PAR(1) = 0.0D0
  PAR(2) = 2.0D0
  PAR(3) = 0.0D0
  PAR(4) = 0.0D0
  PAR(5) = 0.0D0
  PAR(6) = 1.0D0
  PAR(7) = 0.0D0
END SUBROUTINE STPNT

SUBROUTINE BCND(NDIM,PAR,ICP,NBC,U0,U1,FB,IJAC,DBC)
  IMPLICIT NONE
  INTEGER, INTENT(IN) :: NDIM, ICP(*), NBC, IJAC
  DOUBLE PRECISION, INTENT(IN) :: PAR(*), U0(NDIM), U1(NDIM)
  DOUBLE PRECISION, INTENT(OUT) :: FB(NBC)
  DOUBLE PRECISION, INTENT(INOUT) :: DBC(NBC,*)
  DOUBLE PRECISION :: C, S

  C = COS(0.5D0*PAR(1))
  S = SIN(0.5D0*PAR(1))
  ! clamp, s = 0: q = (1,0,0,0), r = 0
  FB(1) = U0(7) - 1.0D0
  FB(2) = U0(8)
  FB(3) = U0(9)
  FB(4) = U0(10)
  FB(5) = U0(11)
  FB(6) = U0(12)
  FB(7) = U0(13)
  ! sleeve, s = 1: r = (1,0,0), q = rotation by phi about x
  ! (three independent conditions; the spurious root q -> -q is
  ! rejected by continuity from phi = 0)
  FB(8)  = U1(11) - 1.0D0
  FB(9)  = U1(12)
  FB(10) = U1(13)
  FB(11) = U1(9)
  FB(12) = U1(10)
  FB(13) = U1(8)*C - U1(7)*S
  ! optional: torque as a true parameter
  IF (NBC >= 14) FB(14) = U0(4) - PAR(7)
END SUBROUTINE BCND

SUBROUTINE ICND(NDIM,PAR,ICP,NINT,U,UOLD,UDOT,UPOLD,FI,IJAC,DINT)
  ! phase condition: G(U_old) . U integrated over s (G(U_old).U_old = 0)
  IMPLICIT NONE
  INTEGER, INTENT(IN) :: NDIM, ICP(*), NINT, IJAC
  DOUBLE PRECISION, INTENT(IN) :: PAR(*)
  DOUBLE PRECISION, INTENT(IN) :: U(NDIM), UOLD(NDIM), UDOT(NDIM), UPOLD(NDIM)
  DOUBLE PRECISION, INTENT(OUT) :: FI(NINT)
  DOUBLE PRECISION, INTENT(INOUT) :: DINT(NINT,*)

  FI(1) = (UOLD(2)*U(3)  - UOLD(3)*U(2))  &
        + (UOLD(5)*U(6)  - UOLD(6)*U(5))  &
        + (UOLD(9)*U(10) - UOLD(10)*U(9)) &
        + (UOLD(12)*U(13) - UOLD(13)*U(12))
END SUBROUTINE ICND

SUBROUTINE FOPT(NDIM,U,ICP,PAR,IJAC,FS,DFDU,DFDP)
  IMPLICIT NONE
  INTEGER, INTENT(IN) :: NDIM, ICP(*), IJAC
  DOUBLE PRECISION, INTENT(IN) :: U(NDIM), PAR(*)
  DOUBLE PRECISION, INTENT(OUT) :: FS
  DOUBLE PRECISION, INTENT(INOUT) :: DFDU(NDIM), DFDP(*)
  FS = 0.0D0
END SUBROUTINE FOPT

SUBROUTINE PVLS(NDIM,U,PAR)
  IMPLICIT NONE
  INTEGER, INTENT(IN) :: NDIM
  DOUBLE PRECISION, INTENT(IN) :: U(NDIM)
  DOUBLE PRECISION, INTENT(INOUT) :: PAR(*)
  DOUBLE PRECISION, EXTERNAL :: GETP
  PAR(4) = GETP('BV0', 4, U)   ! Q = M1(0)
  PAR(5) = GETP('BV1', 1, U)   ! T = F1(1)
END SUBROUTINE PVLS
