function [theta, phi] = kb_backproject(m, p, thetamax, exact)
  % KB_BACKPROJECT  Backward model (Eqs. 13-16): pixels (N x 2, toolbox origin) -> (theta, phi).
  %   exact = false: the paper's first-order Taylor inverse of the asymmetric shift, Eq. (16);
  %   exact = true: the same Newton step iterated to convergence (NOT IN PAPER).
  if nargin < 4, exact = false; end
  q = kb_unpack(p);
  xd = [(m(:,1) - q.u0)/q.mu, (m(:,2) - q.v0)/q.mv];
  x = xd;
  if any([q.l; q.m] ~= 0) && any([q.i; q.j] ~= 0)
    for it = 1:(1 + 49*exact)
      [th, ph] = finv(x, q.k, thetamax);
      [s, M] = shift_and_matrix(th, ph, q);
      G = x + s - xd;
      % solve (I + M) * step = G per point
      a = 1 + M(:,1); b = M(:,2); c = M(:,3); d = 1 + M(:,4);
      det = a.*d - b.*c;
      step = [(d.*G(:,1) - b.*G(:,2))./det, (a.*G(:,2) - c.*G(:,1))./det];
      x = x - step;
      if exact && max(abs(step(:))) <= 1e-15 * max(1, max(abs(xd(:)))), break; end
    end
  end
  [theta, phi] = finv(x, q.k, thetamax);
end

function [theta, phi] = finv(x, k, thetamax)
  % F^-1: r = |x|, phi = atan2(y, x), theta from r(theta) = r by safeguarded Newton.
  r = sqrt(x(:,1).^2 + x(:,2).^2);
  phi = atan2(x(:,2), x(:,1));
  rfun = @(t) k(1)*t + k(2)*t.^3 + k(3)*t.^5 + k(4)*t.^7 + k(5)*t.^9;
  dfun = @(t) k(1) + 3*k(2)*t.^2 + 5*k(3)*t.^4 + 7*k(4)*t.^6 + 9*k(5)*t.^8;
  r = min(r, rfun(thetamax));
  lo = zeros(size(r)); hi = thetamax * ones(size(r));
  t = min(r / k(1), thetamax);
  for it = 1:100
    f = rfun(t) - r;
    lo(f < 0) = t(f < 0); hi(f > 0) = t(f > 0);
    tn = t - f ./ dfun(t);
    bad = ~(tn >= lo & tn <= hi);
    tn(bad) = 0.5 * (lo(bad) + hi(bad));
    tn(f == 0) = t(f == 0);
    done = all(abs(tn - t) <= 1e-15 * max(1, t));
    t = tn;
    if done, break; end
  end
  theta = t;
end

function [s, M] = shift_and_matrix(th, ph, q)
  % s = S(Phi) (Eq. 14) and M = dS/dPhi * (dF/dPhi)^-1 (Eq. 15) in quotient form, finite at theta = 0.
  c = cos(ph); sn = sin(ph);
  B = [c, sn, cos(2*ph), sin(2*ph)];
  dB = [-sn, c, -2*sin(2*ph), 2*cos(2*ph)];
  Fi = B*q.i; Fj = B*q.j; dFi = dB*q.i; dFj = dB*q.j;
  L = q.l(1)*th + q.l(2)*th.^3 + q.l(3)*th.^5;   Lt = q.l(1) + q.l(2)*th.^2 + q.l(3)*th.^4;
  Mp = q.m(1)*th + q.m(2)*th.^3 + q.m(3)*th.^5;  Mt = q.m(1) + q.m(2)*th.^2 + q.m(3)*th.^4;
  dL = q.l(1) + 3*q.l(2)*th.^2 + 5*q.l(3)*th.^4;
  dM = q.m(1) + 3*q.m(2)*th.^2 + 5*q.m(3)*th.^4;
  ur = [c, sn]; uph = [-sn, c];
  s = (L.*Fi).*ur + (Mp.*Fj).*uph;
  dS_dth = (dL.*Fi).*ur + (dM.*Fj).*uph;
  dS_dph_over_th = Lt.*(dFi.*ur + Fi.*uph) + Mt.*(dFj.*uph - Fj.*ur);
  k = q.k;
  d1 = k(1) + 3*k(2)*th.^2 + 5*k(3)*th.^4 + 7*k(4)*th.^6 + 9*k(5)*th.^8;
  rt = k(1) + k(2)*th.^2 + k(3)*th.^4 + k(4)*th.^6 + k(5)*th.^8;
  % M = dS/dth * ur' / r' + (dS/dph / th) * uph' / (r / th), stored row-major [M11 M12 M21 M22]
  M = [dS_dth(:,1).*ur(:,1)./d1 + dS_dph_over_th(:,1).*uph(:,1)./rt, ...
       dS_dth(:,1).*ur(:,2)./d1 + dS_dph_over_th(:,1).*uph(:,2)./rt, ...
       dS_dth(:,2).*ur(:,1)./d1 + dS_dph_over_th(:,2).*uph(:,1)./rt, ...
       dS_dth(:,2).*ur(:,2)./d1 + dS_dph_over_th(:,2).*uph(:,2)./rt];
end
